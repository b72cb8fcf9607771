"""The documentation: it owns itself (no link out of the repository), its links resolve, its
command reference lists every command and flag, and its tutorial and README example run.

The tutorial's ```sh blocks are run in a temporary folder that holds a link to the bundled
``datasets/``, with the ``omnical`` of this interpreter first on the ``PATH``; lines ending in
``# ros`` need a live ROS 2 system and are skipped.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
BENCHMARKS_README = ROOT / "benchmarks" / "README.md"
PAGES = sorted(DOCS.glob("*.md"))
#: Every Markdown file the repository's documentation consists of.
DOCUMENTS = [README, BENCHMARKS_README, *PAGES]

_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.MULTILINE | re.DOTALL)
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
ROS_MARK = re.compile(r"#\s*ros\s*$")


def _blocks(path: Path, language: str) -> list[str]:
    return [body for lang, body in _FENCE.findall(path.read_text(encoding="utf-8"))
            if lang == language]


def _prose(text: str) -> str:
    """The text outside fenced code blocks."""
    return _FENCE.sub("", text)


def _anchors(text: str) -> set[str]:
    """GitHub's anchors of a Markdown page's headings."""
    out = set()
    for line in _prose(text).splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            slug = re.sub(r"[^\w\- ]", "", title).replace(" ", "-")
            out.add(slug)
    return out


def test_the_documentation_exists():
    names = {p.name for p in PAGES}
    assert {"formats.md", "conventions.md", "commands.md", "tutorial.md"} <= names
    assert BENCHMARKS_README.is_file()


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_reference_outside_the_repository(path):
    text = path.read_text(encoding="utf-8")
    assert "../shared" not in text
    assert "/work/" not in text
    assert "CONVENTIONS.md" not in text


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(path):
    text = path.read_text(encoding="utf-8")
    broken = []
    for target in _LINK.findall(_prose(text)):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            broken.append(target)
            continue
        if not dest.is_relative_to(ROOT):
            broken.append(f"{target} (outside the repository)")
            continue
        if anchor and dest.suffix == ".md" and anchor not in _anchors(
                dest.read_text(encoding="utf-8")):
            broken.append(f"{target} (no such heading)")
    assert not broken, f"{path.name}: broken links {broken}"


def test_command_reference_lists_every_command_and_flag():
    from calib.cli.main import build_parser

    text = (DOCS / "commands.md").read_text(encoding="utf-8")
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    missing = []
    for name, p in sub.choices.items():
        if f"## `omnical {name}`" not in text:
            missing.append(name)
        missing += [f"{name} {o}" for a in p._actions for o in a.option_strings
                    if o not in ("-h", "--help") and f"`{o}" not in text]
    assert not missing, f"docs/commands.md lacks {missing}: run python docs/gen_commands.py"


def _environment() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


def _workspace(tmp_path: Path) -> Path:
    (tmp_path / "datasets").symlink_to(ROOT / "datasets", target_is_directory=True)
    return tmp_path


def tutorial_script() -> str:
    """The tutorial's shell commands without the ROS-only lines, as one bash script."""
    lines = ["set -euo pipefail"]
    for block in _blocks(DOCS / "tutorial.md", "sh"):
        lines += [line for line in block.splitlines() if not ROS_MARK.search(line)]
    return "\n".join(lines) + "\n"


def test_tutorial_marks_its_ros_lines():
    ros = [line for block in _blocks(DOCS / "tutorial.md", "sh")
           for line in block.splitlines() if ROS_MARK.search(line)]
    assert any(line.startswith("ros2 bag record") for line in ros)
    assert any(line.startswith("ros2 control load_controller") for line in ros)
    assert not any(line.startswith("ros2") for line in tutorial_script().splitlines())


@pytest.mark.slow
def test_tutorial_runs_on_the_bundled_data(tmp_path):
    work = _workspace(tmp_path)
    done = subprocess.run(["bash", "-c", tutorial_script()], cwd=work, env=_environment(),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    for name in ("robot.yaml", "calib.yaml", "report/index.html", "odom.mcap", "odom.tum",
                 "omni_params.yaml"):
        assert (work / "tutorial" / name).is_file(), name
    assert "omni_wheel_drive_controller" in (work / "tutorial" / "omni_params.yaml").read_text()


@pytest.mark.slow
def test_readme_python_example_runs(tmp_path):
    (example,) = _blocks(README, "python")
    work = _workspace(tmp_path)
    done = subprocess.run([sys.executable, "-c", example], cwd=work, env=_environment(),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "wheel_1" in done.stdout
    assert (work / "calib.yaml").is_file()
