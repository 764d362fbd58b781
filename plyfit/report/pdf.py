"""The report as an A4 PDF document (matplotlib's PdfPages only, no other dependency).

The same blocks as the HTML (:mod:`.blocks`): headings, paragraphs, tables with units and
flags, warnings and notes are set as text on A4 portrait pages; each figure starts a page of
its own, drawn as vector graphics at (at most) the text width with its number, title and
caption, and the text flows on below it. Text is wrapped with the real glyph widths of the
fonts (measured once with the Agg renderer), so nothing runs off the page. No time stamp:
the same folder gives the same bytes.
"""
from __future__ import annotations

import io
from dataclasses import dataclass
from functools import lru_cache

import matplotlib.text
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from .. import __version__
from ..plots.style import pyplot
from .blocks import Box, Bullets, Figure, FigureRef, Heading, Para, Run, Section, Table, runs

plt = pyplot()

A4_IN = (8.27, 11.69)                   # portrait, inches
MARGIN_IN = (0.75, 0.8, 0.75, 0.75)     # left, top, right, bottom
TEXT_W_IN = A4_IN[0] - MARGIN_IN[0] - MARGIN_IN[2]
BODY_PT, SMALL_PT, TABLE_PT, H2_PT, H3_PT = 9.0, 8.0, 7.5, 12.5, 10.0
LEADING = 1.32
COLOURS = {"flag": "#a03000", "note": "#8a8a70", "warn": "#e69b00", "box": "#9aa0c0", "grey": "#555555"}
CELL_PAD_PT = 3.0
NO_LIGATURES = ("-liga",)   # "fi" stays two letters: the PDF's text can be searched and copied


@dataclass(frozen=True)
class _Font:
    family: str = "DejaVu Sans"
    weight: str = "normal"
    style: str = "normal"
    size: float = BODY_PT
    colour: str = "#111111"

    def prop(self) -> FontProperties:
        return FontProperties(family=self.family, weight=self.weight, style=self.style, size=self.size)


def _font(style: str, size: float) -> _Font:
    if style == "b":
        return _Font(weight="bold", size=size)
    if style == "i":
        return _Font(style="italic", size=size)
    if style == "mono":
        return _Font(family="DejaVu Sans Mono", size=size * 0.95)
    if style == "flag":
        return _Font(weight="bold", size=size, colour=COLOURS["flag"])
    return _Font(size=size)


@lru_cache(maxsize=1)
def _renderer():
    from matplotlib.backends.backend_agg import RendererAgg
    return RendererAgg(10, 10, 720)     # 720 dpi: widths in tenths of a point (Agg rounds to pixels)


@lru_cache(maxsize=20000)
def _width_pt(text: str, font: _Font) -> float:
    if text == " ":   # the renderer gives blanks no width of their own: measure one between letters
        return _width_pt("a a", font) - _width_pt("aa", font)
    w, _, _ = _renderer().get_text_width_height_descent(text, font.prop(), ismath=False)
    return float(w) / 10.0


def _wrap(parts: list[Run], width_pt: float, size: float, bold: bool = False) -> list[list[tuple[str, _Font]]]:
    """Greedy line breaking of inline runs at the measured glyph widths."""
    words: list[tuple[str, _Font, bool]] = []           # (word, font, space before it)
    space_before = False
    for r in parts:
        font = _font("b" if bold and r.style == "" else r.style, size)
        chunks = r.text.replace("\n", " ").split(" ")
        for k, w in enumerate(chunks):
            if k > 0:
                space_before = True
            if w:
                words.append((w, font, space_before))
                space_before = False
    lines: list[list[tuple[str, _Font]]] = [[]]
    x = 0.0
    for w, font, sp in words:
        gap = _width_pt(" ", font) if sp and lines[-1] else 0.0
        ww = _width_pt(w, font)
        if lines[-1] and x + gap + ww > width_pt:
            lines.append([])
            x, gap = 0.0, 0.0
        while ww > width_pt and len(w) > 1:            # a word longer than the line: cut it
            k = max(1, int(len(w) * width_pt / ww) - 1)
            lines[-1].append((w[:k], font))
            lines.append([])
            w = w[k:]
            ww = _width_pt(w, font)
            x = 0.0
        if gap and lines[-1]:
            lines[-1].append((" ", font))
        lines[-1].append((w, font))
        x += gap + ww
    return [ln for ln in lines if ln] or [[("", _font("", size))]]


class _Writer:
    """Flows blocks down A4 pages; ``y`` is the distance from the top of the page in inches."""

    def __init__(self, pages: PdfPages, head: str, folder_name: str):
        self.pages, self.head, self.folder_name = pages, head, folder_name
        self.fig = None
        self.y = 0.0
        self.page = 0
        self.n_figure = 0
        self.pending_heading: str | None = None

    # ------------------------------------------------------------------ pages
    def new_page(self, fig=None) -> None:
        self.finish_page()
        self.fig = fig if fig is not None else plt.figure(figsize=A4_IN)
        self.page += 1
        self.y = MARGIN_IN[1]
        grey = _Font(size=7.0, colour=COLOURS["grey"])
        self._text(MARGIN_IN[0], 0.45, self.head, grey)
        right = f"{self.folder_name}  ·  page {self.page}"
        self._text(A4_IN[0] - MARGIN_IN[2] - _width_pt(right, grey) / 72, 0.45, right, grey)
        self.fig.add_artist(Line2D([MARGIN_IN[0] / A4_IN[0], 1 - MARGIN_IN[2] / A4_IN[0]],
                                   [1 - 0.55 / A4_IN[1]] * 2, lw=0.4, color="#999999"))

    def finish_page(self) -> None:
        if self.fig is not None:
            self.pages.savefig(self.fig)
            plt.close(self.fig)
            self.fig = None

    def room(self, height_in: float) -> None:
        """Start a new page unless ``height_in`` fits below the cursor."""
        if self.fig is None or self.y + height_in > A4_IN[1] - MARGIN_IN[3]:
            self.new_page()

    # ------------------------------------------------------------------ drawing primitives
    def _text(self, x_in: float, y_in: float, s: str, font: _Font, va: str = "top") -> None:
        self.fig.text(x_in / A4_IN[0], 1 - y_in / A4_IN[1], s, fontproperties=font.prop(), color=font.colour,
                      va=va, ha="left", parse_math=False, fontfeatures=NO_LIGATURES)

    def _line(self, line: list[tuple[str, _Font]], x_in: float) -> None:
        """One line of mixed fonts on a common baseline (so bold, italic and mono words line up)."""
        x = x_in
        baseline = self.y + 0.8 * max(font.size for _, font in line) / 72
        merged: list[tuple[str, _Font]] = []      # one text per font change: the renderer spaces words
        for s, font in line:
            if merged and merged[-1][1] == font:
                merged[-1] = (merged[-1][0] + s, font)
            else:
                merged.append((s, font))
        for s, font in merged:
            lead = len(s) - len(s.lstrip(" "))   # the renderer drops leading blanks: advance past them
            x += lead * _width_pt(" ", font) / 72
            s = s[lead:]
            if s.strip():
                self._text(x, baseline, s, font, va="baseline")
            x += _width_pt(s, font) / 72

    def _bar(self, x_in: float, y0: float, y1: float, colour: str) -> None:
        self.fig.add_artist(Line2D([x_in / A4_IN[0]] * 2, [1 - y0 / A4_IN[1], 1 - y1 / A4_IN[1]], lw=2.2,
                                   color=colour))

    def lines(self, parts: list[Run], *, size: float = BODY_PT, indent_in: float = 0.0, bold: bool = False,
              bar: str | None = None, first_prefix: str = "", space_after_pt: float = 4.0) -> None:
        width = (TEXT_W_IN - indent_in) * 72
        lh = size * LEADING / 72
        wrapped = _wrap(parts, width, size, bold)
        for k, ln in enumerate(wrapped):
            self.room(lh)
            if bar:
                self._bar(MARGIN_IN[0] + indent_in - 0.1, self.y - 0.02, self.y + lh, bar)
            if k == 0 and first_prefix:
                self._text(MARGIN_IN[0] + indent_in - 0.14, self.y, first_prefix, _font("", size))
            self._line(ln, MARGIN_IN[0] + indent_in)
            self.y += lh
        self.y += space_after_pt / 72

    # ------------------------------------------------------------------ blocks
    def title(self, title: str, subtitle: str, sections: list[Section]) -> None:
        self.new_page()
        self.lines(runs(title), size=16, bold=True, space_after_pt=6)
        self.lines(runs(subtitle), size=BODY_PT, space_after_pt=8)
        self.lines(runs("Contents"), size=H3_PT, bold=True, space_after_pt=2)
        for n, s in enumerate(sections, 1):
            self.lines(runs(f"{n}. {s.title}"), size=BODY_PT, indent_in=0.2, space_after_pt=1)
        self.y += 0.15

    def section(self, n: int, s: Section, figures: dict[str, Figure]) -> None:
        heading = f"{n}. {s.title}"
        first = s.blocks[0] if s.blocks else None
        if isinstance(first, FigureRef) and getattr(figures.get(first.key), "fig", None) is not None:
            self.pending_heading = heading    # drawn on the figure's own page, above it
        else:
            self.room(1.4)                    # keep a heading with what follows
            self.heading(heading)
        for x in s.blocks:
            self.block(x, figures)

    def heading(self, text: str) -> None:
        self.y += 0.08
        self.lines(runs(text), size=H2_PT, bold=True, space_after_pt=1)
        self.fig.add_artist(Line2D([MARGIN_IN[0] / A4_IN[0], 1 - MARGIN_IN[2] / A4_IN[0]],
                                   [1 - self.y / A4_IN[1]] * 2, lw=1.2, color="#333344"))
        self.y += 0.1

    def block(self, x, figures: dict[str, Figure], indent_in: float = 0.0) -> None:
        if isinstance(x, Para):
            bar = COLOURS.get(x.kind) if x.kind else None
            self.lines(x.text, indent_in=indent_in + (0.12 if bar else 0.0), bar=bar)
        elif isinstance(x, Heading):
            self.room(0.6)
            self.lines(runs(x.text), size=H3_PT, bold=True, indent_in=indent_in, space_after_pt=2)
        elif isinstance(x, Table):
            self.table(x, indent_in)
        elif isinstance(x, Bullets):
            bar = COLOURS.get(x.kind) if x.kind else None
            if x.title:
                self.room(0.5)
                self.lines(runs(x.title), size=H3_PT if not bar else BODY_PT, bold=True,
                           indent_in=indent_in + (0.12 if bar else 0.0), bar=bar, space_after_pt=2)
            for it in x.items:
                self.lines(it, indent_in=indent_in + 0.3, bar=bar, first_prefix="•", space_after_pt=2)
            self.y += 0.04
        elif isinstance(x, Box):
            self.room(0.8)
            self.lines(runs(x.title), size=H3_PT, bold=True, indent_in=indent_in + 0.12, bar=COLOURS["box"],
                       space_after_pt=2)
            for y in x.blocks:
                if isinstance(y, Para):
                    self.lines(y.text, indent_in=indent_in + 0.12, bar=COLOURS["box"])
                else:
                    self.block(y, figures, indent_in + 0.12)
            self.y += 0.06
        elif isinstance(x, FigureRef):
            f = figures.get(x.key)
            if f is not None:
                self.figure(f)
        else:
            raise TypeError(f"unknown report block {type(x).__name__}")

    def figure(self, f: Figure) -> None:
        """The figure itself becomes an A4 page: plots at the top (at most the text width),
        number, title and caption below; the following text continues underneath."""
        self.n_figure += 1
        if f.fig is None:   # an image the PDF cannot carry (SVG): say where it is
            self.lines(runs(Run(f"Figure {self.n_figure}. {f.title}. ", "b"), f.caption,
                            " (shown in the HTML report only)"), size=SMALL_PT)
            return
        fig = f.fig
        w, h = fig.get_size_inches()
        scale = min(1.0, TEXT_W_IN / w)
        fw = w * scale
        fh = min(h * scale ** 0.5, A4_IN[1] - MARGIN_IN[1] - MARGIN_IN[3] - 2.2)
        if scale < 1.0:   # a wide figure: shrink its lettering with it (by the square root: stays legible)
            for t in fig.findobj(matplotlib.text.Text):
                t.set_fontsize(t.get_fontsize() * scale ** 0.5)
        self.new_page(fig)
        if self.pending_heading:
            self.heading(self.pending_heading)
            self.pending_heading = None
        fig.set_size_inches(*A4_IN, forward=False)
        top = self.y + 0.05
        rect = ((A4_IN[0] - fw) / 2 / A4_IN[0], 1 - (top + fh) / A4_IN[1], fw / A4_IN[0], fh / A4_IN[1])
        engine = fig.get_layout_engine()
        if engine is not None and hasattr(engine, "set") and "rect" in engine.get():
            engine.set(rect=rect)
        else:   # a figure without constrained layout: move its axes into the rectangle
            for ax in fig.axes:
                x0, y0, aw, ah = ax.get_position().bounds
                ax.set_position([rect[0] + x0 * rect[2], rect[1] + y0 * rect[3], aw * rect[2], ah * rect[3]])
        self.y = top + fh + 0.12
        self.lines(runs(Run(f"Figure {self.n_figure}. {f.title}. ", "b"), f.caption), size=SMALL_PT,
                   space_after_pt=10)

    def table(self, t: Table, indent_in: float = 0.0) -> None:
        size = TABLE_PT
        avail = (TEXT_W_IN - indent_in) * 72
        ncol = max(len(r) for r in ([t.header] if t.header else []) + t.rows)
        head = [runs(h) for h in t.header] if t.header else None
        natural = [0.0] * ncol
        for row in ([head] if head else []) + t.rows:
            for j, c in enumerate(row):
                natural[j] = max(natural[j], sum(_width_pt(r.text, _font(r.style, size)) for r in c)
                                 + 2 * CELL_PAD_PT)
        widths = _fit_columns(natural, avail)
        lh = size * LEADING / 72
        x0 = MARGIN_IN[0] + indent_in

        def row_lines(row, bold):
            return [_wrap(c, max(widths[j] - 2 * CELL_PAD_PT, 10), size, bold) for j, c in enumerate(row)]

        def draw_row(cells, bold, shade):
            height = max(len(c) for c in cells) * lh + 2 * CELL_PAD_PT / 72
            if shade:
                self.fig.add_artist(Rectangle(
                    (x0 / A4_IN[0], 1 - (self.y + height) / A4_IN[1]), sum(widths) / 72 / A4_IN[0],
                    height / A4_IN[1], transform=self.fig.transFigure, color="#eef0f4", lw=0, zorder=0))
            y_top = self.y
            x = x0
            for j, lines in enumerate(cells):
                self.y = y_top + CELL_PAD_PT / 72
                for ln in lines:
                    self._line(ln, x + CELL_PAD_PT / 72)
                    self.y += lh
                x += widths[j] / 72
            self.y = y_top + height
            self.fig.add_artist(Line2D([x0 / A4_IN[0], (x0 + sum(widths) / 72) / A4_IN[0]],
                                       [1 - self.y / A4_IN[1]] * 2, lw=0.4, color="#bbbbbb"))

        def draw_head(cont: bool):
            if t.caption:
                self.lines(runs(Run(t.caption + (" (continued)" if cont else ""), "b")), size=SMALL_PT,
                           indent_in=indent_in, space_after_pt=1)
            if head:
                draw_row(row_lines(head, True), True, True)

        body = [row_lines(r, False) for r in t.rows]
        first = max(len(c) for c in body[0]) * lh if body else 0
        head_h = (SMALL_PT * LEADING / 72 if t.caption else 0) + (
            max(len(c) for c in row_lines(head, True)) * lh if head else 0)
        self.room(head_h + first + 0.15)
        draw_head(False)
        for cells, raw in zip(body, t.rows):
            height = max(len(c) for c in cells) * lh + 2 * CELL_PAD_PT / 72
            if self.y + height > A4_IN[1] - MARGIN_IN[3]:
                self.new_page()
                draw_head(True)
            if t.header is None:   # key-value table: the key in bold
                cells = [row_lines([raw[0]], True)[0]] + cells[1:]
            draw_row(cells, False, False)
        self.y += 0.12


def _fit_columns(natural: list[float], avail: float) -> list[float]:
    """Column widths [pt]: the natural ones when they fit, else the widest columns are capped
    (all to one width L, chosen so the table fills ``avail``) and their cells wrap."""
    if sum(natural) <= avail:
        return natural
    lo, hi = 0.0, max(natural)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if sum(min(w, mid) for w in natural) > avail:
            hi = mid
        else:
            lo = mid
    return [min(w, lo) for w in natural]


def render(title: str, subtitle: str, sections: list[Section], figures: dict[str, Figure], *,
           folder_name: str = "") -> bytes:
    """The report as PDF bytes: A4 pages, numbered figures with captions, the tables and warnings."""
    buf = io.BytesIO()
    meta = {"Creator": f"plyfit {__version__}", "CreationDate": None, "Title": title}
    with plt.rc_context({"pdf.fonttype": 42, "svg.hashsalt": "plyfit"}):
        with PdfPages(buf, metadata=meta) as pages:
            w = _Writer(pages, title, folder_name)
            w.title(title, subtitle, sections)
            for n, s in enumerate(sections, 1):
                w.section(n, s, figures)
            w.finish_page()
    return buf.getvalue()
