# The two commands of the README:
#   make demo   design, fabricate, simulate and report the built-in motorcycle example
#   make test   run the whole test suite (installs what the tests need first)
#   make app    start the browser app (anaglyph-caustics serve) and open it
.PHONY: demo test bench lint app

demo:
	scripts/setup.sh
	.venv/bin/anaglyph-caustics demo -o anaglyph-demo --force

app:
	scripts/setup.sh --app
	.venv/bin/anaglyph-caustics serve --open

test:
	scripts/setup.sh --test
	.venv/bin/python -m pytest

bench:
	scripts/setup.sh --test
	for b in benchmarks/bench_*.py; do echo "== $$b"; .venv/bin/python $$b || exit 1; done

# ruff, import-linter and mypy come pinned with the dev extra that setup.sh --test installs
lint:
	scripts/setup.sh --test
	.venv/bin/ruff check src tests benchmarks docs scripts
	.venv/bin/lint-imports
	.venv/bin/mypy
