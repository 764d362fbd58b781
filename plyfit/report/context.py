"""What a section is built from: the loaded folder, its analysis, and a place to draw figures."""
from __future__ import annotations

from dataclasses import dataclass, field

from .analysis import Analysis
from .blocks import Figure, FigureRef
from .folder import Folder


@dataclass
class Context:
    """Passed to every section's ``build``. ``keep_figures``: keep the matplotlib figures open
    (the PDF lays them out after all sections are built)."""

    folder: Folder
    analysis: Analysis
    keep_figures: bool = False
    figures: dict[str, Figure] = field(default_factory=dict)

    @property
    def simulation(self) -> bool:
        return self.folder.kind == "simulate"

    @property
    def measured(self) -> str:
        return "simulated" if self.simulation else "measured"

    def figure(self, key: str, title: str, caption: str, fig, size: str = "") -> FigureRef:
        """Register a drawn figure (PNG for the HTML, the figure itself for the PDF) and return
        the block that places it."""
        from ..plots.style import pyplot
        plt = pyplot()

        from .figures import to_png
        self.figures[key] = Figure(key, title, caption, to_png(fig), fig if self.keep_figures else None, size)
        if not self.keep_figures:
            plt.close(fig)
        return FigureRef(key)

    def image(self, key: str, title: str, caption: str, data: bytes, mime: str) -> FigureRef:
        """A stored image (diagnosis.png or .svg) placed as it is; the PDF carries a PNG only."""
        fig = None
        if mime == "image/png" and self.keep_figures:
            from .figures import fig_image
            fig = fig_image(data, title)
        self.figures[key] = Figure(key, title, caption, data, fig, "", mime)
        return FigureRef(key)
