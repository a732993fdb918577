"""A live window for ``render_mode="human"`` and ``analysis/play.py`` (pygame, as Gymnasium's
BipedalWalker uses): frames from :class:`~taichi_quad.envs.render.Renderer` shown as they come.

Without a display (no ``DISPLAY`` / ``WAYLAND_DISPLAY`` and no ``SDL_VIDEODRIVER`` chosen):

* ``Window(...)`` (``headless="raise"``, what ``analysis/play.py`` opens) raises
  :class:`ViewerUnavailable` with a one-line hint: record a video with ``python
  analysis/video.py`` instead;
* ``Window(..., headless="offscreen")`` (what an env's ``render_mode="human"`` opens, at its first
  frame) draws on SDL's off-screen driver, as BipedalWalker's window does on such a machine, and
  warns once with the same hint (:class:`ViewerWarning`): tools that build an env in every
  advertised render mode (Gymnasium's ``check_env``) then run headless.

Without pygame, both raise :class:`ViewerUnavailable`.  ``SDL_VIDEODRIVER=dummy`` gives a window
that draws off-screen without a warning (for tests and screenshots).
"""
import os
import warnings
from typing import Optional

import numpy as np

HINT = "use python analysis/video.py to record the policy to figures/policy.mp4 instead"


class ViewerUnavailable(RuntimeError):
    """No window can be opened here (no display, or pygame missing)."""


class ViewerWarning(UserWarning):
    """A human-mode window draws off-screen: there is no display to show it on."""


def no_display_reason() -> Optional[str]:
    """Why no window can open here, or None if one can (as far as the environment tells)."""
    try:
        import pygame  # noqa: F401
    except ImportError:
        return "pygame is not installed (pip install -e '.[viewer]')"
    if os.environ.get("SDL_VIDEODRIVER"):
        return None
    if os.name == "posix" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        import sys

        if sys.platform != "darwin":
            return "no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    return None


class Window:
    """A pygame window of ``width x height`` showing RGB frames (H, W, 3) uint8."""

    def __init__(self, width: int, height: int, title: str = "taichi_quad", fps: Optional[float] = 25.0,
                 headless: str = "raise"):
        if headless not in ("raise", "offscreen"):
            raise ValueError(f"headless: expected 'raise' or 'offscreen', got {headless!r}")
        why = no_display_reason()
        self.offscreen = False
        if why:
            if headless == "raise" or why.startswith("pygame"):
                raise ViewerUnavailable(f"cannot open a window: {why}; {HINT}")
            warnings.warn(ViewerWarning(f"{why}: the window draws off-screen and shows nothing; {HINT}"),
                          stacklevel=3)
            self.offscreen = True
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        try:
            pygame.display.init()  # without a display, SDL 2 falls back to its off-screen driver
            pygame.font.init()
            self.screen = pygame.display.set_mode((int(width), int(height)))
        except pygame.error as exc:
            raise ViewerUnavailable(f"cannot open a window: {exc}; {HINT}") from exc
        pygame.display.set_caption(title)
        self.pg = pygame
        self.clock = pygame.time.Clock()
        self.fps = fps
        self.font = pygame.font.Font(None, 20)
        self.closed = False

    def show(self, frame: np.ndarray, lines=()) -> None:
        """Draw ``frame`` and the text ``lines`` (top left), flip, keep to ``fps``."""
        pg = self.pg
        surf = pg.surfarray.make_surface(np.ascontiguousarray(np.asarray(frame).swapaxes(0, 1)))
        self.screen.blit(surf, (0, 0))
        for i, line in enumerate(lines):
            self.screen.blit(self.font.render(str(line), True, (20, 20, 20)), (8, 6 + 18 * i))
        pg.display.flip()
        if self.fps:
            self.clock.tick(self.fps)

    def events(self):
        """The pygame events since the last call; a window-close event marks the window closed."""
        evs = self.pg.event.get()
        if any(e.type == self.pg.QUIT for e in evs):
            self.closed = True
        return evs

    def pixels(self) -> np.ndarray:
        """What the window shows now, (H, W, 3) uint8 (for screenshots and tests)."""
        return self.pg.surfarray.array3d(self.screen).swapaxes(0, 1).copy()

    def save(self, path) -> None:
        self.pg.image.save(self.screen, str(path))

    def close(self) -> None:
        """Close the window (safe to call again)."""
        if self.closed and not self.pg.display.get_init():
            return
        self.closed = True
        self.pg.display.quit()
