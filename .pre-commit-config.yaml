# Checks run on `git commit` once `pre-commit install` is done (pre-commit comes with the
# dev extra). The same checks as `make lint`: ruff, the import layers and mypy on the public
# API; the last two use the project's .venv (scripts/setup.sh --test), where they are pinned
# in pyproject.toml. ruff-format is not used: the code is formatted by hand.
repos:
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v6.0.0
    hooks:
      - id: trailing-whitespace
        exclude: ^src/anaglyph_caustics/app/static/vendor/
      - id: end-of-file-fixer
        exclude: ^src/anaglyph_caustics/app/static/vendor/
      - id: check-yaml
      - id: check-toml
      - id: check-merge-conflict
      - id: check-added-large-files
        args: ["--maxkb=1024"]
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff
        args: ["--no-fix"]
        files: ^(src|tests|benchmarks|docs|scripts)/
  - repo: local
    hooks:
      - id: import-linter
        name: import layers (lint-imports)
        entry: env PYTHONPATH=src .venv/bin/lint-imports
        language: system
        pass_filenames: false
        files: ^src/.*\.py$
      - id: mypy
        name: mypy (the public API, [tool.mypy] in pyproject.toml)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        files: ^src/.*\.py$
