"""Off-screen rendering that draws under any SDL driver, and the envs' text overlay.

``render_mode="rgb_array"`` gives real pictures with the ``offscreen`` driver (the default set
here when there is no display), with ``dummy`` (where highway-env's own viewer draws nothing:
see [`OffscreenViewer`][momentum_highway.envs.rendering.OffscreenViewer]) and with a display (nothing is shown, the surfaces are read).
"""

from __future__ import annotations

import os
import tempfile
import warnings
from typing import Protocol, runtime_checkable


def _default_to_offscreen() -> None:
    # Headless by default: SDL's offscreen driver needs no display. (Under the "dummy" driver
    # highway-env turns drawing off; OffscreenViewer turns it back on.) SDL reads the variable
    # when pygame.display.init() runs (in EnvViewer.__init__), so setting it any time before works.
    if not os.environ.get("DISPLAY") and "SDL_VIDEODRIVER" not in os.environ:
        os.environ["SDL_VIDEODRIVER"] = "offscreen"


# Only an environment variable, so it costs nothing at import; doing it here as well keeps
# stock highway-env viewers opened in this process (e.g. highway-v0 under a wrapper) headless.
_default_to_offscreen()

import numpy as np  # noqa: E402
import pygame  # noqa: E402
from highway_env.envs.common.graphics import EnvViewer  # noqa: E402

from momentum_highway.metrics import threshold_status  # noqa: E402
from momentum_highway.units import to_kmh  # noqa: E402


def ensure_headless() -> None:
    """Prepare SDL for off-screen drawing; call before pygame opens a display.

    Besides the driver default, gives SDL a private runtime dir when none is set, which
    silences its "XDG_RUNTIME_DIR not set" complaint. The dir is made here, on the first viewer,
    not at import, so merely importing the package leaves nothing behind in the temp folder;
    once made, the variable is set and later calls reuse it.
    """
    _default_to_offscreen()
    if "XDG_RUNTIME_DIR" not in os.environ:
        os.environ["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="momentum-highway-sdl-")


class OffscreenViewer(EnvViewer):
    """highway-env's viewer that always draws its off-screen surfaces when asked for images.

    ``EnvViewer`` turns itself off (``enabled = False``) when ``SDL_VIDEODRIVER=dummy``, so under
    that driver every ``rgb_array`` frame is the blank surface it started with. Drawing on a
    ``pygame.Surface`` needs no display under any driver, only showing a window does; so an
    off-screen viewer (highway-env's ``offscreen_rendering``, the default for ``rgb_array``)
    stays enabled whatever the driver, and a ``human`` viewer keeps highway-env's rule.

    Parameters
    ----------
    env : highway_env.envs.common.abstract.AbstractEnv
        The env drawn.
    config : dict, optional
        The viewer's config (``offscreen_rendering``, screen size, ...); default the env's.

    Raises
    ------
    DisplayUnavailable
        For a window (not off-screen) when SDL cannot open a display
        ([`open_display`][momentum_highway.envs.rendering.open_display]).
    """

    def __init__(self, env, config: dict | None = None) -> None:
        ensure_headless()  # before EnvViewer.__init__, which calls pygame.display.init()
        offscreen = (config or env.config)["offscreen_rendering"]
        open_display(offscreen)
        super().__init__(env, config)
        if self.offscreen:
            self.enabled = True


class DisplayUnavailable(RuntimeError):
    """SDL cannot open a display with the driver asked for, and a window was wanted."""


_FALLBACK_DRIVERS = ("offscreen", "dummy")
"""Drivers tried, in order, when the one asked for cannot open and only surfaces are drawn."""


def open_display(offscreen: bool = True) -> str:
    """Initialise pygame's display; return the SDL driver in use.

    An off-screen viewer draws on surfaces only, so when the driver asked for cannot open
    (``SDL_VIDEODRIVER=x11`` with no display, a driver SDL lacks) it falls back to SDL's
    ``offscreen`` (else ``dummy``) driver with one warning line; the user's variable is
    left as it was. A window (``render_mode="human"``) needs the driver: refused with
    [`DisplayUnavailable`][momentum_highway.envs.rendering.DisplayUnavailable] in one line.

    Parameters
    ----------
    offscreen : bool, default True
        Only surfaces are drawn (fall back to another driver if need be); False: a window is
        wanted.

    Returns
    -------
    str
        The SDL driver in use.

    Raises
    ------
    DisplayUnavailable
        When the driver asked for cannot open and a window is wanted, or no driver opens.
    """
    if pygame.display.get_init():
        return pygame.display.get_driver()
    asked = os.environ.get("SDL_VIDEODRIVER")
    try:
        pygame.display.init()
        return pygame.display.get_driver()
    except pygame.error as exc:
        reason = str(exc) or "no display"
    if not offscreen:
        raise DisplayUnavailable(
            f"SDL_VIDEODRIVER={asked or '(unset)'} cannot open a display ({reason}); "
            "render_mode='human' needs one: set DISPLAY, or use render_mode='rgb_array'")
    for driver in _FALLBACK_DRIVERS:
        os.environ["SDL_VIDEODRIVER"] = driver
        try:
            pygame.display.init()
        except pygame.error:
            continue
        else:
            warnings.warn(f"SDL_VIDEODRIVER={asked or '(unset)'} cannot open ({reason}); "
                          f"drawing off-screen with the {driver} driver instead",
                          stacklevel=3)
            return driver
        finally:
            if asked is None:
                os.environ.pop("SDL_VIDEODRIVER", None)
            else:
                os.environ["SDL_VIDEODRIVER"] = asked
    raise DisplayUnavailable(f"SDL_VIDEODRIVER={asked or '(unset)'} cannot open ({reason}), "
                             "nor can SDL's offscreen or dummy driver: no frame can be drawn")


@runtime_checkable
class OverlayEnv(Protocol):
    """An env that says where its picture is centred and draws its own overlay (our envs).

    [`ensure_drawing_viewer`][momentum_highway.envs.rendering.ensure_drawing_viewer] gives such an env a [`MomentumViewer`][momentum_highway.envs.rendering.MomentumViewer]; asking for the
    two methods instead of the env class keeps this module free of the env module, which
    imports it.
    """

    def view_center(self):
        """Where the picture is centred, m (world coordinates)."""
        ...

    def draw_overlay(self, surface) -> None:
        """Draw the env's overlay on the viewer's surface.

        Parameters
        ----------
        surface : highway_env.envs.common.graphics.WorldSurface
            The viewer's surface.
        """
        ...


def ensure_drawing_viewer(env) -> None:
    """Make ``env``'s ``rgb_array`` frames real pictures under any SDL driver.

    For a highway-env env whose viewer is not open yet, opens an [`OffscreenViewer`][momentum_highway.envs.rendering.OffscreenViewer]
    (``AbstractEnv.render`` then uses it instead of making a plain ``EnvViewer``); an open
    off-screen viewer that highway-env disabled under the dummy driver is enabled again.
    Does nothing for other render modes.

    Parameters
    ----------
    env : gymnasium.Env
        A highway-env env or a wrapper of one.
    """
    base = env.unwrapped
    if getattr(base, "render_mode", None) != "rgb_array":
        return
    viewer = getattr(base, "viewer", None)
    if viewer is None:
        # Our envs (an OverlayEnv) get their own viewer, stock ones highway-env's, kept drawing.
        base.viewer = (MomentumViewer if isinstance(base, OverlayEnv) else OffscreenViewer)(base)
    elif viewer.offscreen and not viewer.enabled:
        viewer.enabled = True


def draw_frame(env) -> np.ndarray:
    """The current ``rgb_array`` picture of a highway-env env (H x W x 3 uint8).

    What ``env.render()`` draws, without its side effect on highway-env's automatic rendering:
    ``render()`` sets ``enable_auto_render``, after which a stock env's ``_simulate`` draws
    every intermediate frame again and throws it away, doubling the cost of a recorder that
    captures each frame itself.

    Parameters
    ----------
    env : gymnasium.Env
        A highway-env env (or a wrapper of one) made with ``render_mode="rgb_array"``.

    Returns
    -------
    numpy.ndarray
        H x W x 3 uint8.
    """
    ensure_drawing_viewer(env)
    viewer = env.unwrapped.viewer
    viewer.display()
    return viewer.get_image()


class MomentumViewer(OffscreenViewer):
    """The off-screen viewer, centred where the env says, with the env's overlay drawn on top.

    The overlay is drawn unless the env's config says ``"overlay": False``.

    Parameters
    ----------
    env : OverlayEnv
        An env with ``view_center()`` and ``draw_overlay(surface)``
        ([`OverlayEnv`][momentum_highway.envs.rendering.OverlayEnv]).
    config : dict, optional
        The viewer's config; default the env's.
    """

    def __init__(self, env, config: dict | None = None) -> None:
        super().__init__(env, config)
        # pygame was (re)initialised: fonts made under an earlier init are invalid.
        _FONT_CACHE.clear()

    def window_position(self) -> np.ndarray:
        """Where the picture is centred: the env's ``view_center()``, m (world coordinates)."""
        return np.asarray(self.env.view_center(), dtype=float)

    def display(self) -> None:
        """Draw the scene, then the env's overlay (and show it, with a window)."""
        super().display()
        if not self.enabled:
            return
        if self.env.config.get("overlay", True):
            self.env.draw_overlay(self.sim_surface)
        if not self.offscreen:
            self.screen.blit(self.sim_surface, (0, 0))
            pygame.display.flip()


_FONT_CACHE: dict[int, pygame.font.Font] = {}


def font(size: int) -> pygame.font.Font:
    # Closing a viewer calls pygame.quit(), which invalidates every font made before it.
    """pygame's default font at ``size`` pixels, cached (the cache is renewed after
    ``pygame.quit()``, which invalidates every font made before it).

    Parameters
    ----------
    size : int
        The font's size, pixels.

    Returns
    -------
    pygame.font.Font
    """
    if not pygame.font.get_init():
        pygame.font.init()
        _FONT_CACHE.clear()
    if size not in _FONT_CACHE:
        _FONT_CACHE[size] = pygame.font.Font(None, size)
    return _FONT_CACHE[size]


def draw_text_box(surface, lines: list[tuple[str, tuple[int, int, int]]], topleft=(6, 6),
                  size: int = 18, anchor_bottom: bool = False) -> None:
    """Opaque white panel with coloured lines of text (legible in any video codec).

    Parameters
    ----------
    surface : pygame.Surface
        Where the panel is drawn.
    lines : list of tuple
        ``(text, (r, g, b))`` per line, top first; nothing is drawn without lines.
    topleft : tuple of int, default (6, 6)
        The panel's corner, pixels from the top left (from the bottom left with
        ``anchor_bottom``).
    size : int, default 18
        The font's size, pixels.
    anchor_bottom : bool, default False
        Measure ``topleft[1]`` from the bottom of the surface.
    """
    f = font(size)
    rendered = [f.render(text, True, color) for text, color in lines]
    if not rendered:
        return
    w = max(r.get_width() for r in rendered) + 10
    h = sum(r.get_height() + 2 for r in rendered) + 8
    if anchor_bottom:
        topleft = (topleft[0], surface.get_height() - h - topleft[1])
    panel = pygame.Surface((w, h), pygame.SRCALPHA)
    panel.fill((255, 255, 255, 225))
    surface.blit(panel, topleft)
    y = topleft[1] + 4
    for r in rendered:
        surface.blit(r, (topleft[0] + 5, y))
        y += r.get_height() + 2


def speed_lines(vehicle, dv_self_max: float, dv_other_max: float) -> list:
    """Speed, reference speed and dv exposure of one vehicle, as overlay lines.

    A dv line is red only when over its threshold (``metrics.threshold_status``) and says
    "at cap" when held at it.

    Parameters
    ----------
    vehicle : MomentumVehicle
        The vehicle (its ``kind``, ``mass``, ``speed``, and ``reference_speed``,
        ``dv_self``, ``dv_other`` where it has them).
    dv_self_max, dv_other_max : float
        The thresholds, m/s.

    Returns
    -------
    list of tuple
        Four ``(text, (r, g, b))`` lines, speeds in km/h, for
        [`draw_text_box`][momentum_highway.envs.rendering.draw_text_box].
    """
    ok, bad, ink = (20, 120, 20), (200, 20, 20), (20, 20, 20)
    ds, do = getattr(vehicle, "dv_self", 0.0), getattr(vehicle, "dv_other", 0.0)

    def dv_line(name: str, dv: float, threshold: float) -> tuple[str, tuple[int, int, int]]:
        status = threshold_status(dv, threshold)
        # Three decimals: an excess just over the tolerance (0.0036 km/h) shows as one.
        text = f"{name} = {to_kmh(dv):6.3f} / {to_kmh(threshold):.2f} km/h"
        text += {"over": "  over", "at cap": "  at cap", "below": ""}[status]
        return text, bad if status == "over" else ok

    return [
        (f"{vehicle.kind}  {vehicle.mass:.0f} kg", ink),
        (f"v = {to_kmh(vehicle.speed):5.1f} km/h   v* = "
         f"{to_kmh(getattr(vehicle, 'reference_speed', vehicle.speed)):5.1f} km/h", ink),
        dv_line("dv_self", ds, dv_self_max),
        dv_line("dv_other", do, dv_other_max),
    ]
