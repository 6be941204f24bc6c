"""``--tiles URL``: the one way the page may reach beyond this machine, an online map under the plan view.

The template is the usual slippy-map form (``https://tile.openstreetmap.org/{z}/{x}/{y}.png``):
http(s), a host, and the three placeholders ``{z}``, ``{x}``, ``{y}``, nothing else in braces. The
browser fetches the tiles itself (the server never does); without ``--tiles`` the page's
Content-Security-Policy allows no other origin at all, so nothing leaves the machine.
"""

from __future__ import annotations

import argparse
import re
from urllib.parse import urlsplit

__all__ = ["csp", "tile_template"]

_PLACEHOLDER = re.compile(r"\{[^{}]*\}")
_NEEDED = {"{z}", "{x}", "{y}"}


def tile_template(text: str) -> str:
    """``text`` if it is a usable tile URL template (an argparse ``type``: ArgumentTypeError otherwise)."""
    parts = urlsplit(text)
    if parts.scheme not in ("http", "https") or not parts.hostname or any(c.isspace() for c in text):
        raise argparse.ArgumentTypeError(f"tile URL must be http(s)://HOST/...{{z}}/{{x}}/{{y}}..., got {text!r}")
    found = set(_PLACEHOLDER.findall(text))
    if found != _NEEDED:
        extra = sorted(found - _NEEDED)
        why = f"unknown placeholder {extra[0]}" if extra else f"missing {', '.join(sorted(_NEEDED - found))}"
        raise argparse.ArgumentTypeError(f"tile URL {text!r}: {why} (it needs {{z}}, {{x}} and {{y}})")
    if "{" in _PLACEHOLDER.sub("", text) or "}" in _PLACEHOLDER.sub("", text):
        raise argparse.ArgumentTypeError(f"tile URL {text!r}: unbalanced braces")
    return text


def csp(tiles: str | None) -> str:
    """The page's Content-Security-Policy: its own origin only, plus the tile server's images when asked.

    Plotly needs inline styles and ``eval`` (its WebGL shaders are compiled from generated code).
    """
    img = "'self' data: blob:"
    if tiles is not None:
        parts = urlsplit(tiles)
        img += f" {parts.scheme}://{parts.netloc}"
    return (f"default-src 'self'; script-src 'self' 'unsafe-eval'; style-src 'self' 'unsafe-inline'; "
            f"img-src {img}; connect-src 'self'; font-src 'self' data:; worker-src 'self' blob:")
