"""The colour-blind-safe palette of the package's pictures (Okabe & Ito, "Color Universal
Design", 2008): the frames and GIFs (`env.render`) and the experiment plots share it. Imports
nothing."""

from __future__ import annotations

OKABE_ITO: dict[str, tuple[int, int, int]] = {
    "black": (0, 0, 0),
    "orange": (230, 159, 0),
    "sky_blue": (86, 180, 233),
    "bluish_green": (0, 158, 115),
    "yellow": (240, 228, 66),
    "blue": (0, 114, 178),
    "vermillion": (213, 94, 0),
    "reddish_purple": (204, 121, 167),
}

# line and bar colours of the plots, in order (black last: it reads as "no colour")
SERIES = ("blue", "orange", "bluish_green", "vermillion", "reddish_purple", "sky_blue", "yellow", "black")


def series_colour(i: int) -> str:
    """The i-th series colour as a matplotlib hex string (cycling through SERIES)."""
    r, g, b = OKABE_ITO[SERIES[i % len(SERIES)]]
    return f"#{r:02x}{g:02x}{b:02x}"
