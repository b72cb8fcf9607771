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


@pytest.mark.parametrize(("value", "std", "text"), [
    # two significant digits of the std when it starts with 1, else one; the value to match
    (190.14, 0.93, "190.1 ± 0.9"), (190.14, 0.14, "190.14 ± 0.14"),
    (190.14, 0.0196, "190.140 ± 0.020"), (1.0, 0.197, "1.00 ± 0.20"),
    (0.0123456, 0.00096, "0.0123 ± 0.0010"),
    (9.96, 0.96, "10.0 ± 1.0"), (1.0, 9.6, "1 ± 10"),  # the rounding carries a digit
    (1234.5, 56.0, "1230 ± 60"), (1234.5, 5.6, "1235 ± 6"), (2.5, 1.0, "2.5 ± 1.0"),
    (0.25, 0.3, "0.3 ± 0.3"), (-0.25, 0.3, "-0.3 ± 0.3"),  # halves away from zero
    # negative values, and no "-0"
    (-190.14, 0.93, "-190.1 ± 0.9"), (-0.04, 0.9, "0.0 ± 0.9"), (-3e-9, 0.5, "0.0 ± 0.5"),
    # a std larger than the value
    (0.3, 5.0, "0 ± 5"), (12.0, 340.0, "0 ± 300"), (0.0, 0.0123, "0.000 ± 0.012"),
    # very large and very small magnitudes: mantissas of one power of ten
    (1.2345e-7, 3e-9, "(1.23 ± 0.03)e-07"), (1.2345e8, 4.4e5, "(1.235 ± 0.004)e+08"),
    (-6.02e23, 1.1e21, "(-6.020 ± 0.011)e+23"), (0.0, 1e-9, "(0.0 ± 1.0)e-09"),
    (999999.0, 1.0, "999999.0 ± 1.0"), (1e6, 1.0, "(1.0000000 ± 0.0000010)e+06"),
    # an exact value, no std, a std that is not one, a value that is not one
    (5.0, 0.0, "5 ± 0"), (190.14, None, "190.14"), (1.0, math.nan, "1 ± n/a"),
    (1.0, -0.1, "1 ± n/a"), (1.0, math.inf, "1 ± n/a"), (math.nan, 0.9, "n/a ± 0.9"),
    (None, None, "n/a"), (math.inf, 1.0, "n/a ± 1"),
])
def test_format_with_std(value, std, text) -> None:
    assert html.format_with_std(value, std) == text
    assert html.format_with_std(value, std, "mm") == text + " mm"


def test_format_with_std_keeps_the_digits_the_std_supports() -> None:
    rng = np.random.default_rng(3)
    for _ in range(2000):
        std = 10.0 ** rng.uniform(-2.9, 5.9)
        value = rng.normal(0.0, 10.0 ** rng.uniform(-2.9, 5.9))
        text = html.format_with_std(value, std)
        power = 0
        if text.startswith("("):  # (mantissa ± mantissa)e+NN
            text, exponent = text[1:].split(")e")
            power = int(exponent)
            assert not 1e-3 <= max(abs(value), std) < 1e6
        v_text, s_text = text.split(" ± ")
        shown_v, shown_s = float(v_text) * 10.0**power, float(s_text) * 10.0**power
        assert abs(shown_s - std) <= 0.25 * std  # one digit at worst: 2.5 shown as 3
        assert abs(shown_v - value) <= 0.5 * shown_s * (1 + 1e-9)  # to the std's last digit
        if "." in s_text:  # the same decimals; one significant digit, or two from a 1
            assert len(v_text.split(".")[1]) == len(s_text.split(".")[1])
            digits = s_text.replace(".", "").lstrip("0")
            # two digits from a first digit 1 (0.197 is shown 0.20), else one
            assert len(digits) == (2 if digits[0] == "1" or digits == "20" else 1), s_text


def test_measured_cells_are_numbers_of_a_table() -> None:
    table = html.Table(("wheel", "radius (mm)"), [("w1", html.Measured(40.0123, 0.0042))])
    text = html.render(html.Page("t", [html.Section("s", [table])]))
    assert '<td class="num">40.012 ± 0.004</td>' in text
    assert html.format_value(html.Measured(1.0, None)) == "1"
