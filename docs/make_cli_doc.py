"""Regenerate the per-command sections of docs/cli.md from the argument parser.

Usage: python docs/make_cli_doc.py   (rewrites docs/cli.md from "## `anaglyph-caustics design`" on;
the hand-written introduction above it is kept).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from anaglyph_caustics import cli

DOC = Path(__file__).with_name("cli.md")
ORDER = ["design", "simulate", "refine", "report", "export", "sweep", "demo", "examples",
         "serve"]


def _usage(p: argparse.ArgumentParser) -> str:
    text = p.format_usage().replace("usage: ", "")
    return re.sub(r"\s+", " ", text).strip()


def _opt_name(a: argparse.Action) -> str:
    if not a.option_strings:
        return a.metavar or a.dest
    names = ", ".join(a.option_strings)
    if a.nargs == 0:
        return names
    if a.metavar is not None:
        mv = " ".join(a.metavar) if isinstance(a.metavar, tuple) else a.metavar
    elif a.choices is not None:
        mv = "{" + ",".join(map(str, a.choices)) + "}"
    else:
        mv = a.dest.upper()
    return f"{names} {mv}"


def section(name: str, p: argparse.ArgumentParser) -> str:
    """Return the Markdown section of one subcommand: usage and a table per option group."""
    out = [f"## `anaglyph-caustics {name}`", "", p.description or "", "", "```",
           _usage(p), "```", ""]
    for group in p._action_groups:
        acts = [a for a in group._group_actions if a.help != argparse.SUPPRESS
                and not isinstance(a, argparse._HelpAction)]
        if not acts:
            continue
        title = group.title
        title = {"positional arguments": "Arguments",
                 "options": "Inputs and output"}.get(title, title)
        out += [f"**{title[0].upper() + title[1:]}**", "", "| option | meaning (unit, default) |",
                "|---|---|"]
        for a in acts:
            help_text = (a.help or "").replace("|", "\\|").replace("%%", "%")
            out.append(f"| `{_opt_name(a)}` | {help_text} |")
        out.append("")
    return "\n".join(out)


def main():
    """Write docs/cli.md from the command line parser."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    text = DOC.read_text()
    head = text[: text.index("## `anaglyph-caustics design`")]
    body = "\n".join(section(n, sub.choices[n]) for n in ORDER)
    DOC.write_text(head + body)


if __name__ == "__main__":
    main()
