"""How :mod:`vtex.viz` pictures look: background, text and scalar bars, in one frozen
:class:`Style` that :func:`vtex.viz.plotter` takes (``style=``), instead of state of the module.

Examples
--------
>>> from vtex.viz import Style
>>> small = Style().scaled(150)  # a 150-pixel-high window: text at its smallest scale
>>> small.font_scale, small.bar("det J", 0)["title_font_size"]
(0.3, 5)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

__all__ = ["Style"]


@dataclass(frozen=True)
class Style:
    """Background, text and scalar bars of a :func:`vtex.viz.plotter` picture.

    Font sizes are those of a window at least 700 pixels high; `font_scale` scales them
    (never below 5 points), by default by the window's height over 700, within [0.3, 1]:
    small windows get small text.

    Parameters
    ----------
    background : str
        Colour behind every panel (and the legend's).
    text_color : str
        Colour of titles.
    text_size : int
        Titles at the upper edge of a panel.
    bar_title_size, bar_label_size : int
        Scalar bars' titles and labels.
    bar_format : str
        printf format of scalar bars' labels.
    font_scale : float, optional
        Fixed text scale; default from the window's height (:meth:`scaled`).

    Examples
    --------
    >>> from vtex.viz import Style
    >>> Style().scaled(1400).font_scale, Style(font_scale=0.5).scaled(1400).font_scale
    (1.0, 0.5)
    """

    background: str = "#1c1e24"
    text_color: str = "white"
    text_size: int = 11
    bar_title_size: int = 14
    bar_label_size: int = 12
    bar_format: str = "%.3g"
    font_scale: float | None = None

    def scaled(self, height: int) -> Style:
        """This style for a window `height` pixels high: `font_scale` set, if it was not.

        Parameters
        ----------
        height : int
            The window's height in pixels.

        Returns
        -------
        Style
            ``self`` when `font_scale` is set; else a copy with ``font_scale = height / 700`` within
            [0.3, 1].
        """
        if self.font_scale is not None:
            return self
        return replace(self, font_scale=min(1.0, max(0.3, height / 700)))

    def _step(self) -> float:
        """Height between stacked bars, a fraction of the panel: text never shrinks below 5
        points, so small windows space their bars wider."""
        return min(0.3, 0.15 / (1.0 if self.font_scale is None else self.font_scale) ** 0.5)

    def bars_height(self, count: int) -> float:
        """The fraction of the key panel's height that `count` stacked bars take, from its bottom.

        Parameters
        ----------
        count : int
            How many bars.

        Returns
        -------
        float
            Where the legend above them may start to be drawn (0 without bars).
        """
        return 0.0 if count <= 0 else 0.04 + self._step() * (count - 1) + 0.1

    def _size(self, points: int) -> int:
        return max(5, round(points * (1.0 if self.font_scale is None else self.font_scale)))

    def bar(self, title: str, position: int) -> dict:
        """``scalar_bar_args`` of a horizontal scalar bar in the key panel, the `position`-th from its bottom.

        The key panel is the picture's left column, beside the views.

        Parameters
        ----------
        title : str
            The bar's title.
        position : int
            0 for the lowest bar, 1 for the one above it, ...

        Returns
        -------
        dict
            Keyword arguments of ``pyvista.Plotter.add_scalar_bar``.
        """
        return {"title": title, "vertical": False, "position_x": 0.16, "position_y": 0.04 + self._step() * position,
                "height": 0.07, "width": 0.68, "title_font_size": self._size(self.bar_title_size),
                "label_font_size": self._size(self.bar_label_size), "fmt": self.bar_format,
                "n_labels": 3}

    def text(self, plotter, text: str) -> None:
        """Write `text` at the upper edge of `plotter`'s current panel.

        Parameters
        ----------
        plotter : pyvista.Plotter
            The plotter; the text goes to its current panel.
        text : str
            The text.
        """
        plotter.add_text(text, position="upper_edge", font_size=self._size(self.text_size), color=self.text_color)
