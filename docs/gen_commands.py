"""Write ``docs/commands.md`` from the real ``omnical`` parsers.

Run ``python docs/gen_commands.py`` (or ``--check`` to compare with the committed file) after a
command or a flag changes. Every subcommand the installed ``omnical`` registers is listed, its
description, every option with its default, and one example from :data:`EXAMPLES`.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
TARGET = DOCS / "commands.md"

#: One example per command, run from the repository root on the bundled data.
EXAMPLES = {
    "info": "omnical info datasets/omr4_d_umbmark.mcap --robot omr4",
    "convert": "omnical convert datasets/omr4_c_circle.mcap -o circle_csv --robot omr4",
    "calibrate": ("omnical calibrate datasets/omr4_a_exciting.mcap datasets/omr4_b_exciting.mcap "
                  "datasets/omr4_c_circle.mcap --robot omr4 -o calib.yaml --report report"),
    "evaluate": ("omnical evaluate datasets/omr4_d_umbmark.mcap --robot calib.yaml "
                 "--baseline omr4 --tum tum"),
    "export": ("omnical export calib.yaml --to omni-wheel-drive-controller -o params.yaml "
               "--logs datasets/omr4_a_exciting.mcap datasets/omr4_b_exciting.mcap "
               "datasets/omr4_c_circle.mcap"),
    "odom": ("omnical odom datasets/omr4_d_umbmark.mcap --robot calib.yaml -o odom.mcap "
             "--tum odom.tum"),
    "plan": "omnical plan --robot omr4 --reference fixes --runs 8 -o plan",
    "power": "omnical power --robot omr4 -o power",
    "simulate": ("omnical simulate --robot omr4 --trajectory exciting --duration 60 --seed 1 "
                 "--slip 0.01 -o run.mcap"),
    "validate": "omnical validate --scenario standard --robots 20 --seed 1 --workers 2 -o results",
}

_RST_LITERAL = re.compile(r"``([^`]+)``")
_RST_ROLE = re.compile(r":(?:mod|func|class|meth|data|attr):`~?([^`]+)`")


def _text(s: str | None) -> str:
    """Help text with reStructuredText literals and roles turned into Markdown code."""
    s = _RST_ROLE.sub(r"`\1`", s or "")
    return _RST_LITERAL.sub(r"`\1`", s)


def _cell(s: str) -> str:
    return " ".join(s.split()).replace("|", "\\|")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(sorted(action.choices.items()))
    raise SystemExit("omnical has no subcommands")


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        shown = action.metavar or action.dest
        return f"`{shown}`" + (" ..." if action.nargs in ("+", "*") else "")
    metavar = ""
    if action.nargs != 0:
        mv = action.metavar
        if mv is None and action.choices is not None:
            mv = "{" + ",".join(map(str, action.choices)) + "}"
        mv = mv or action.dest.upper()
        metavar = f" {mv}" + (" ..." if action.nargs in ("+", "*") else "")
    return ", ".join(f"`{o}{metavar}`" for o in action.option_strings)


def _default(action: argparse.Action) -> str:
    if action.required:
        return "required"
    d = action.default
    if d is None or d is argparse.SUPPRESS or isinstance(d, bool) or action.nargs == 0:
        return ""
    return f"`{d}`"


def _section(name: str, p: argparse.ArgumentParser, summary: str) -> list[str]:
    out = [f"## `omnical {name}`", "", _cell(summary) + ".", "", "```text"]
    usage = p.format_usage().strip().removeprefix("usage: ").splitlines()
    pad = len("usage: ")
    usage = usage[:1] + [line[pad:] if line[:pad].isspace() else line for line in usage[1:]]
    out += [*usage, "```", ""]
    desc = _text(p.description).strip()
    if desc:
        out += [desc, ""]
    for group in p._action_groups:
        actions = [a for a in group._group_actions if not isinstance(a, argparse._HelpAction)]
        if not actions:
            continue
        title = group.title or "options"
        out += [f"**{title}**" + (f": {_cell(group.description)}" if group.description else ""),
                "", "| argument | default | meaning |", "|---|---|---|"]
        for a in actions:
            helptext = p._get_formatter()._expand_help(a) if a.help else ""
            out.append(f"| {_flags(a)} | {_default(a)} | {_cell(_text(helptext))} |")
        out.append("")
    example = EXAMPLES.get(name)
    out += ["Example:", "", "```sh", example if example else f"omnical {name} --help", "```", ""]
    return out


def render() -> str:
    """The whole of ``commands.md``."""
    os.environ["COLUMNS"] = "100"  # argparse wraps the usage lines at the terminal width
    from calib.cli.main import build_parser

    parser = build_parser()
    subs = _subparsers(parser)
    summaries = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            summaries = {c.dest: c.help or "" for c in action._choices_actions}
    lines = [
        "# Command reference",
        "",
        "<!-- Generated by docs/gen_commands.py from the real parsers; do not edit by hand. -->",
        "",
        "One program, `omnical`, with one subcommand per task. Every subcommand has `--help`; the",
        "conventions shared by all of them (outputs, `--json`, exit codes) are in",
        "[conventions.md](conventions.md), the files they read and write in",
        "[formats.md](formats.md). The examples run from the repository root on the bundled",
        "logs of `datasets/` (`omr4` is a built-in robot preset).",
        "",
        "| command | what it does |",
        "|---|---|",
    ]
    lines += [f"| [`{n}`](#omnical-{n}) | {_cell(summaries.get(n, ''))} |" for n in subs]
    lines.append("")
    for name, p in subs.items():
        lines += _section(name, p, summaries.get(name, ""))
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="exit 1 if docs/commands.md differs from what the parsers give")
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        same = TARGET.is_file() and TARGET.read_text(encoding="utf-8") == text
        print("docs/commands.md is up to date" if same else
              "docs/commands.md is stale: run python docs/gen_commands.py", file=sys.stderr)
        return 0 if same else 1
    TARGET.write_text(text, encoding="utf-8")
    print(f"wrote {TARGET}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
