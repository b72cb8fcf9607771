"""Write ``docs/layout.md``: every module of ``calib`` and ``sim``, one line each.

Run ``python docs/gen_layout.py`` after a module is added, moved or its docstring's first
sentence changes (``--check`` compares with the committed file and exits 1 when it differs).
Each line is the module's path and the first sentence of its docstring, so the layout page says
what the code says of itself.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
TARGET = DOCS / "layout.md"

#: The packages listed, and what each is for (the page's section headings).
PACKAGES = {
    "calib": "the library and the `omnical` command line",
    "sim": "the simulator, validation batches and planning (`sim` imports `calib`, never the "
           "reverse)",
}

_RST_LITERAL = re.compile(r"``([^`]+)``")
_RST_ROLE = re.compile(r":(?:mod|func|class|meth|data|attr):`~?([^`]+)`")


def first_sentence(path: Path) -> str:
    """The first sentence of a module's docstring as Markdown (empty without a docstring): up
    to the first ``.`` or ``:`` followed by a space (or the end) outside a code span."""
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    para = " ".join(doc.strip().split("\n\n", 1)[0].split())
    para = _RST_ROLE.sub(lambda x: f"`{x.group(1)}`", para)
    para = _RST_LITERAL.sub(lambda x: f"`{x.group(1)}`", para)
    code = False
    for i, ch in enumerate(para):
        if ch == "`":
            code = not code
        elif ch in ".:" and not code and (i + 1 == len(para) or para[i + 1] == " "):
            return para[:i]
    return para


def render() -> str:
    """The page's text."""
    out = ["# Code layout", "",
           "Every module of the library and the simulator with the first sentence of its "
           "docstring, made by `python docs/gen_layout.py` (a test checks that it is current). "
           "How the parts fit together: [methods.md](methods.md); the rules the layout keeps "
           "(no module over 700 lines, `sim` on public `calib` modules only, no library module "
           "importing a command line or the demo) are tested in `tests/test_layout.py`.", ""]
    for pkg, what in PACKAGES.items():
        out += [f"## `{pkg}/`: {what}", "", "| module | what it holds |", "|---|---|"]
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            cell = first_sentence(path).replace("|", "\\|")
            out.append(f"| `{rel}` | {cell} |")
        out.append("")
    return "\n".join(out)


def main(argv: list[str]) -> int:
    text = render()
    if "--check" in argv:
        same = TARGET.is_file() and TARGET.read_text(encoding="utf-8") == text
        if not same:
            sys.stderr.write(f"{TARGET} is out of date: run python docs/gen_layout.py\n")
        return 0 if same else 1
    TARGET.write_text(text, encoding="utf-8")
    sys.stdout.write(f"wrote {TARGET}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
