"""Static ``index.html`` pages for report folders: figures and tables, no server, no script.

A report folder (``omnical calibrate --report``, ``omnical validate``, ``make demo``) holds PNG
plots and data files; :func:`write_index` adds an ``index.html`` that shows them, so the folder
opens in any browser. The page is self-contained: one inline style sheet, no JavaScript, no
external URL; figures and file links are relative paths inside the folder, and every one of them
must exist when the page is written.

API
---
A :class:`Page` is a title and a list of :class:`Section`; a section holds items:

- :class:`Text`: a paragraph (plain text, escaped);
- :class:`Figure`: a PNG (or any image) in the folder, shown with a caption;
- :class:`Table`: columns and rows of values, built directly or with
  :meth:`Table.from_mapping` (one row per key) and :meth:`Table.from_records` (one row per
  mapping, e.g. per run);
- :class:`Files`: links to other files of the folder (``summary.json``, ``results.csv``).

:func:`read_page` parses a page back (with :mod:`html.parser`, checking that every element is
closed in order) into its title, headings, tables, image sources and links: what the tests of
every report check.

Cell values are formatted by :func:`format_value` (floats to 6 significant digits, NaN and None
as ``n/a``), unless they are already strings; a :class:`Measured` cell (a value with its
standard deviation) shows both rounded to the std (:func:`format_with_std`: ``190.1 ± 0.9``).
Units belong in the column headers (``radius (mm)``), not in the cells.

Example::

    from calib import html
    page = html.Page("Validation batch", [
        html.Section("Summary", [html.Table.from_mapping({"robots": 200, "coverage": 0.951})]),
        html.Section("Plots", [html.Figure("rmse.png", "RMSE against the bound")]),
        html.Section("Files", [html.Files(["summary.json", "results.parquet"])]),
    ])
    html.write_index("RESULTS_DIR", page)        # -> RESULTS_DIR/index.html
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from html import escape
from html.parser import HTMLParser
from numbers import Integral, Real
from pathlib import Path, PurePosixPath
from typing import Any

from calib.errors import InputError
from calib.files import atomic_write
from calib.types import PathLike

__all__ = [
    "INDEX_NAME",
    "Figure",
    "Files",
    "Item",
    "Measured",
    "Page",
    "PageOutline",
    "Section",
    "Table",
    "Text",
    "format_value",
    "format_with_std",
    "read_page",
    "render",
    "write_index",
]

#: File name of the page :func:`write_index` writes.
INDEX_NAME = "index.html"

_STYLE = """
body { font-family: sans-serif; margin: 2em auto; max-width: 70em; padding: 0 1em;
       color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; }
p.subtitle { color: #555; }
table { border-collapse: collapse; margin: 0.8em 0 1.2em; font-size: 0.9em; }
caption { text-align: left; font-weight: bold; padding-bottom: 0.3em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; }
th { background: #f2f2f2; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #444; font-size: 0.9em; }
"""


#: The sign between a value and its standard deviation.
PLUS_MINUS = "\u00b1"
#: Beyond these magnitudes (of the larger of |value| and std) :func:`format_with_std` writes
#: both as mantissas of one power of ten.
_PLAIN_RANGE = (1e-3, 1e6)


def _std_place(std: float) -> int:
    """The decimal place (power of ten) of the last digit kept of a positive, finite std: two
    significant digits when the first is 1, else one; two when rounding makes it 1 (0.96 ->
    1.0)."""
    e = math.floor(math.log10(std))
    place = e - 1 if std / 10.0**e < 2.0 else e
    if _round_half_away(std / 10.0**place) * 10.0**place >= 10.0 ** (e + 1):  # 0.96 -> 1, 9.6 -> 10
        place = e  # the new first digit is 1: two digits, the last one where it was
    return place


def _round_half_away(x: float) -> float:
    """``x`` rounded to an integer, halves away from zero (as by hand, not to even)."""
    return math.copysign(math.floor(abs(x) + 0.5), x)


def _fixed(x: float, decimals: int) -> str:
    """``x`` with ``decimals`` decimals, never ``-0``."""
    text = f"{x:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def format_with_std(value: float | None, std: float | None, unit: str = "") -> str:
    """``value ± std`` with the value rounded to the digits its standard deviation supports.

    The rule: the std keeps two significant digits when its first digit is 1 and one otherwise
    (0.197 gives ``0.20``; a std that rounds up to a new first digit 1 keeps two, so 0.96 gives
    ``1.0`` and 9.6 gives ``10``); the value is rounded
    to the same decimal place (``190.14, 0.93`` gives ``190.1 ± 0.9``; ``190.14, 0.14`` gives
    ``190.14 ± 0.14``; ``1234.5, 56`` gives ``1230 ± 60``; halves round away from zero).
    When the larger of ``|value|`` and the std is 1e6 or more or below 1e-3, both are written
    as mantissas of its power of ten: ``(1.23 ± 0.03)e-07``.

    Parameters
    ----------
    value : float or None
        The estimate, in ``unit``.
    std : float or None
        Its standard deviation, in ``unit``.
    unit : str
        Appended after a space (leave it empty when the column header gives the unit).

    Returns
    -------
    str
        Plain text (not yet escaped). Edge cases: a std of 0 (an exact value) gives the value
        to 6 significant digits and ``± 0``; a std of None the value alone, to 6 significant
        digits; a NaN, infinite or negative std the value and ``± n/a``; a value that is None,
        NaN or infinite ``n/a`` (with the std, if it has one).
    """
    tail = f" {unit}" if unit else ""
    v = math.nan if value is None else float(value)
    if not math.isfinite(v):
        return "n/a" + ("" if std is None else f" {PLUS_MINUS} {format_value(std)}") + tail
    if std is None:
        return f"{v:.6g}{tail}"
    s = float(std)
    if not math.isfinite(s) or s < 0:
        return f"{v:.6g} {PLUS_MINUS} n/a{tail}"
    if s == 0:
        return f"{v:.6g} {PLUS_MINUS} 0{tail}"
    place = _std_place(s)
    top = max(abs(v), s)
    power = math.floor(math.log10(top)) if top > 0 else 0
    if _PLAIN_RANGE[0] <= top < _PLAIN_RANGE[1]:
        power = 0
    step = 10.0 ** (place - power)
    mv = _round_half_away(v / 10.0**power / step) * step
    ms = _round_half_away(s / 10.0**power / step) * step
    digits = max(0, power - place)
    body = f"{_fixed(mv, digits)} {PLUS_MINUS} {_fixed(ms, digits)}"
    return (body if power == 0 else f"({body})e{power:+03d}") + tail


@dataclass(frozen=True)
class Measured:
    """A table cell holding a value and its standard deviation, shown with
    :func:`format_with_std` (the unit belongs in the column header)."""

    value: float | None
    std: float | None

    def __str__(self) -> str:
        return format_with_std(self.value, self.std)


def format_value(value: Any) -> str:
    """The text of a table cell.

    Parameters
    ----------
    value : any
        ``None`` and non-finite floats give ``n/a``; booleans ``yes``/``no``; integers their
        digits; other reals 6 significant digits (``%.6g``); a :class:`Measured` its value and
        std rounded to the std (:func:`format_with_std`); sequences their formatted items
        joined by ``, ``; mappings ``key: value`` pairs joined by ``; ``; anything else ``str``.

    Returns
    -------
    str
        Plain text (not yet escaped).
    """
    if value is None:
        return "n/a"
    if isinstance(value, Measured):
        return str(value)
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, Integral):
        return str(int(value))
    if isinstance(value, Real):
        v = float(value)
        return f"{v:.6g}" if math.isfinite(v) else "n/a"
    if isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return "; ".join(f"{k}: {format_value(v)}" for k, v in value.items())
    if isinstance(value, Iterable):
        return ", ".join(format_value(v) for v in value)
    return str(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, Measured) or (isinstance(value, Real)
                                           and not isinstance(value, bool))


@dataclass(frozen=True)
class Text:
    """A paragraph of plain text."""

    text: str


@dataclass(frozen=True)
class Figure:
    """An image file of the folder with a caption.

    Attributes
    ----------
    src : str
        Path relative to the folder, with ``/`` separators (``"trajectories.png"``).
    caption : str
    """

    src: str
    caption: str = ""


@dataclass(frozen=True)
class Files:
    """Links to files of the folder.

    Attributes
    ----------
    paths : tuple of str
        Paths relative to the folder.
    caption : str
    """

    paths: tuple[str, ...]
    caption: str = ""

    def __init__(self, paths: Iterable[str], caption: str = "") -> None:
        object.__setattr__(self, "paths", tuple(paths))
        object.__setattr__(self, "caption", caption)


@dataclass(frozen=True)
class Table:
    """A table: a header row and rows of cells.

    Attributes
    ----------
    columns : tuple of str
        Header cells.
    rows : tuple of tuple
        Cells, each row as long as ``columns``; formatted by :func:`format_value` unless a
        string. Numbers are right-aligned.
    caption : str
    """

    columns: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]
    caption: str = ""

    def __init__(self, columns: Sequence[str], rows: Iterable[Sequence[Any]],
                 caption: str = "") -> None:
        cols = tuple(str(c) for c in columns)
        body = tuple(tuple(r) for r in rows)
        for i, r in enumerate(body):
            if len(r) != len(cols):
                raise InputError(f"table {caption or cols!r}: row {i} has {len(r)} cells, "
                                 f"expected {len(cols)}")
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "rows", body)
        object.__setattr__(self, "caption", caption)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], caption: str = "",
                     keys: Sequence[str] | None = None, key_header: str = "quantity",
                     value_header: str = "value") -> Table:
        """A two-column table, one row per key.

        Parameters
        ----------
        mapping : mapping
        caption : str
        keys : sequence of str, optional
            Keys to show, in this order (those missing from ``mapping`` are skipped);
            default all, in the mapping's order.
        key_header, value_header : str
            Header cells.
        """
        chosen = list(mapping) if keys is None else [k for k in keys if k in mapping]
        return cls((key_header, value_header), [(k, mapping[k]) for k in chosen], caption)

    @classmethod
    def from_records(cls, records: Sequence[Mapping[str, Any]], caption: str = "",
                     columns: Sequence[str] | None = None,
                     headers: Mapping[str, str] | None = None) -> Table:
        """One row per record (mapping), one column per key.

        Parameters
        ----------
        records : sequence of mapping
        caption : str
        columns : sequence of str, optional
            Keys to show, in this order; default the keys of all records in order of first
            appearance. A record without a key shows ``n/a``.
        headers : mapping, optional
            Header text per key (default the key itself).
        """
        if columns is None:
            seen: dict[str, None] = {}
            for rec in records:
                seen.update(dict.fromkeys(rec))
            columns = list(seen)
        names = headers or {}
        return cls([names.get(c, c) for c in columns],
                   [[rec.get(c) for c in columns] for rec in records], caption)


#: What a section may hold.
Item = Text | Figure | Table | Files


@dataclass(frozen=True)
class Section:
    """A titled part of the page."""

    title: str
    items: tuple[Item, ...] = field(default=())

    def __init__(self, title: str, items: Iterable[Item] = ()) -> None:
        object.__setattr__(self, "title", title)
        object.__setattr__(self, "items", tuple(items))


@dataclass(frozen=True)
class Page:
    """A whole page: title, optional subtitle line, sections in order."""

    title: str
    sections: tuple[Section, ...]
    subtitle: str = ""

    def __init__(self, title: str, sections: Iterable[Section], subtitle: str = "") -> None:
        object.__setattr__(self, "title", title)
        object.__setattr__(self, "sections", tuple(sections))
        object.__setattr__(self, "subtitle", subtitle)

    def referenced_files(self) -> list[str]:
        """Relative paths of every figure and linked file, in page order."""
        out: list[str] = []
        for s in self.sections:
            for item in s.items:
                if isinstance(item, Figure):
                    out.append(item.src)
                elif isinstance(item, Files):
                    out.extend(item.paths)
        return out


def _check_relative(src: str) -> str:
    p = PurePosixPath(src)
    if (not src or "\\" in src or ":" in src or p.is_absolute() or ".." in p.parts
            or src.startswith("//")):
        raise InputError(f"report page: {src!r} must be a relative path inside the folder "
                         "(no URL, no '..')")
    return p.as_posix()


def _render_table(t: Table) -> list[str]:
    out = ["<table>"]
    if t.caption:
        out.append(f"<caption>{escape(t.caption)}</caption>")
    out.append("<thead><tr>" + "".join(f"<th>{escape(c)}</th>" for c in t.columns)
               + "</tr></thead>")
    out.append("<tbody>")
    for row in t.rows:
        cells = []
        for v in row:
            cls = ' class="num"' if _is_number(v) else ""
            cells.append(f"<td{cls}>{escape(format_value(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out += ["</tbody>", "</table>"]
    return out


def _render_item(item: Item) -> list[str]:
    if isinstance(item, Text):
        return [f"<p>{escape(item.text)}</p>"]
    if isinstance(item, Figure):
        src = escape(_check_relative(item.src), quote=True)
        alt = escape(item.caption or item.src, quote=True)
        cap = f"<figcaption>{escape(item.caption)}</figcaption>" if item.caption else ""
        return [f'<figure><img src="{src}" alt="{alt}">{cap}</figure>']
    if isinstance(item, Table):
        return _render_table(item)
    if isinstance(item, Files):
        out = [f"<p>{escape(item.caption)}</p>"] if item.caption else []
        out.append("<ul>")
        for path in item.paths:
            href = escape(_check_relative(path), quote=True)
            out.append(f'<li><a href="{href}">{escape(path)}</a></li>')
        out.append("</ul>")
        return out
    raise InputError(f"report page: cannot render {type(item).__name__}")


def render(page: Page) -> str:
    """The HTML text of ``page`` (HTML5, UTF-8, ending in a newline).

    Raises
    ------
    InputError
        If a figure or file link is not a relative path inside the folder.
    """
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           f"<title>{escape(page.title)}</title>", f"<style>{_STYLE}</style>", "</head>",
           "<body>", f"<h1>{escape(page.title)}</h1>"]
    if page.subtitle:
        out.append(f'<p class="subtitle">{escape(page.subtitle)}</p>')
    for s in page.sections:
        out.append(f"<section><h2>{escape(s.title)}</h2>")
        for item in s.items:
            out += _render_item(item)
        out.append("</section>")
    out += ["</body>", "</html>"]
    return "\n".join(out) + "\n"


def write_index(folder: PathLike, page: Page, name: str = INDEX_NAME) -> Path:
    """Write ``page`` as ``folder/name`` (whole or not at all).

    Parameters
    ----------
    folder : path-like
        The report folder; it must exist and hold every file the page refers to.
    page : Page
    name : str
        File name of the page.

    Returns
    -------
    Path
        The page written.

    Raises
    ------
    InputError
        If a referenced file is missing or not a relative path inside ``folder``.
    """
    root = Path(folder)
    missing = [src for src in page.referenced_files()
               if not (root / _check_relative(src)).is_file()]
    if missing:
        raise InputError(f"{root}: the report page refers to missing files: "
                         + ", ".join(missing))
    text = render(page)
    out = root / name
    with atomic_write(out) as fh:
        fh.write(text)
    return out


# --------------------------------------------------------------------------- reading back
#: Elements without an end tag.
_VOID = frozenset({"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta",
                   "source", "track", "wbr"})


@dataclass(frozen=True)
class PageOutline:
    """What :func:`read_page` found in a page.

    Attributes
    ----------
    title : str
        Text of ``<title>``.
    headings : list of str
        Texts of ``h1`` and ``h2``, in order.
    tables : list of list of list of str
        Each table as rows of cell texts, the header row first.
    captions : list of str
        Each table's caption (``""`` if none), parallel to ``tables``.
    images : list of str
        ``src`` of every ``<img>``.
    links : list of str
        ``href`` of every ``<a>``, ``<link>`` and ``src`` of every ``<script>`` (none are
        written).
    tags : set of str
        Every element name used.
    """

    title: str
    headings: list[str]
    tables: list[list[list[str]]]
    captions: list[str]
    images: list[str]
    links: list[str]
    tags: set[str]

    def table(self, caption: str) -> list[list[str]]:
        """The rows of the first table with this caption.

        Raises
        ------
        KeyError
            If no table has it.
        """
        for t, cap in zip(self.tables, self.captions, strict=True):
            if cap == caption:
                return t
        raise KeyError(caption)


class _Reader(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.title = ""
        self.headings: list[str] = []
        self.tables: list[list[list[str]]] = []
        self.captions: list[str] = []
        self.images: list[str] = []
        self.links: list[str] = []
        self.tags: set[str] = set()
        self.text: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.tags.add(tag)
        if tag == "img":
            self.images.append(a.get("src") or "")
        if tag in ("a", "link") and "href" in a:
            self.links.append(a["href"] or "")
        if tag == "script":
            self.links.append(a.get("src") or "<inline script>")
        if tag == "table":
            self.tables.append([])
            self.captions.append("")
        elif tag == "tr" and self.tables:
            self.tables[-1].append([])
        if tag in ("title", "h1", "h2", "td", "th", "caption"):
            self.text = []
        if tag not in _VOID:
            self.stack.append(tag)

    def handle_startendtag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.handle_starttag(tag, attrs)
        if tag not in _VOID:
            self.stack.pop()

    def handle_endtag(self, tag: str) -> None:
        if tag in _VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            raise InputError(f"HTML page: </{tag}> closes <{self.stack[-1] if self.stack else ''}>"
                             f" at line {self.getpos()[0]}")
        self.stack.pop()
        text = "".join(self.text or []).strip()
        if tag == "title":
            self.title = text
        elif tag in ("h1", "h2"):
            self.headings.append(text)
        elif tag in ("td", "th") and self.tables and self.tables[-1]:
            self.tables[-1][-1].append(text)
        elif tag == "caption" and self.captions:
            self.captions[-1] = text
        if tag in ("title", "h1", "h2", "td", "th", "caption"):
            self.text = None

    def handle_data(self, data: str) -> None:
        if self.text is not None:
            self.text.append(data)


def read_page(text: str) -> PageOutline:
    """Parse an HTML page back into its outline.

    Parameters
    ----------
    text : str
        The page (as :func:`render` writes it, or any HTML).

    Returns
    -------
    PageOutline

    Raises
    ------
    InputError
        If an element is closed out of order or left open.
    """
    r = _Reader()
    r.feed(text)
    r.close()
    if r.stack:
        raise InputError(f"HTML page: unclosed elements {r.stack}")
    return PageOutline(r.title, r.headings, r.tables, r.captions, r.images, r.links, r.tags)
