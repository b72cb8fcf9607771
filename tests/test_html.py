"""calib.html: the static index.html of report folders, written and read back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calib import html
from calib.errors import InputError


def _folder(tmp_path):
    (tmp_path / "plot.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "data.json").write_text("{}")
    return tmp_path


def _page() -> html.Page:
    return html.Page("Batch <1> & co", [
        html.Section("Summary", [
            html.Text("Means over robots; 'quotes' & <tags> are text."),
            html.Table.from_mapping({"robots": 200, "coverage": 0.95123456789, "ok": True,
                                     "missing": None, "nan": math.nan}, "Totals"),
        ]),
        html.Section("Per robot", [
            html.Table.from_records([{"robot": "a", "rmse": np.float64(1.5e-7)},
                                     {"robot": "b", "extra": [1, 2.5]}], "Robots"),
        ]),
        html.Section("Plots", [html.Figure("plot.png", "A plot")]),
        html.Section("Files", [html.Files(["sub/data.json"], "Data")]),
    ], subtitle="seed 1")


def test_page_round_trip(tmp_path) -> None:
    folder = _folder(tmp_path)
    path = html.write_index(folder, _page())
    assert path == folder / "index.html"
    out = html.read_page(path.read_text(encoding="utf-8"))
    assert out.title == "Batch <1> & co"
    assert out.headings == ["Batch <1> & co", "Summary", "Per robot", "Plots", "Files"]
    assert out.table("Totals") == [["quantity", "value"], ["robots", "200"],
                                   ["coverage", "0.951235"], ["ok", "yes"], ["missing", "n/a"],
                                   ["nan", "n/a"]]
    assert out.table("Robots") == [["robot", "rmse", "extra"], ["a", "1.5e-07", "n/a"],
                                   ["b", "n/a", "1, 2.5"]]
    assert out.images == ["plot.png"] and out.links == ["sub/data.json"]
    assert "script" not in out.tags
    text = path.read_text(encoding="utf-8")
    assert "<tags>" not in text and "&lt;tags&gt;" in text
    assert "http" not in text and "//" not in text.replace("<!DOCTYPE", "")


def test_every_reference_must_exist_and_stay_inside(tmp_path) -> None:
    folder = _folder(tmp_path)
    for src in ("missing.png", "../plot.png", "/etc/passwd", "http://example.com/a.png",
                "//cdn/x.png", "C:\\x.png", ""):
        page = html.Page("t", [html.Section("s", [html.Figure(src)])])
        with pytest.raises(InputError):
            html.write_index(folder, page)
    with pytest.raises(InputError, match=r"missing files: nope\.json"):
        html.write_index(folder, html.Page("t", [html.Section("s", [html.Files(["nope.json"])])]))
    assert not (folder / "index.html").exists()


def test_table_rows_must_match_columns() -> None:
    with pytest.raises(InputError, match="row 1 has 1 cells, expected 2"):
        html.Table(("a", "b"), [(1, 2), (3,)], "T")
    t = html.Table.from_mapping({"a": 1, "b": 2, "c": 3}, keys=["c", "zz", "a"])
    assert t.rows == (("c", 3), ("a", 1))


@pytest.mark.parametrize(("value", "text"), [
    (None, "n/a"), (True, "yes"), (False, "no"), (np.int64(7), "7"), (0.1 + 0.2, "0.3"),
    (np.float32(2.5), "2.5"), (-math.inf, "n/a"), (123456789.0, "1.23457e+08"),
    ({"a": 1, "b": [0.5, None]}, "a: 1; b: 0.5, n/a"), ("x", "x"),
])
def test_format_value(value, text) -> None:
    assert html.format_value(value) == text


def test_read_page_refuses_misnested_html() -> None:
    with pytest.raises(InputError, match="closes"):
        html.read_page("<html><body><table><tr><td>x</tr></td></table></body></html>")
    with pytest.raises(InputError, match="unclosed"):
        html.read_page("<html><body><p>x")
    out = html.read_page('<html><head><script src="https://x/y.js"></script></head>'
                         '<body><img src="a.png"/></body></html>')
    assert out.links == ["https://x/y.js"] and out.images == ["a.png"]
