"""Headless video: a gymnasium wrapper that captures every simulation frame off-screen.

mp4 files are H.264 / yuv420p with the moov atom first (``+faststart``), so browsers play
them; a path ending in ``.gif`` gives an animated GIF (frames strided to ``gif_fps``).
Frames are real pictures under any SDL driver (``envs.rendering.OffscreenViewer``), and a
video whose frames are all identical (blank, or frozen) warns with :class:`FrozenVideoWarning`.

gymnasium's ``RecordVideo`` works too, with every simulation frame, once highway-env is told
about it: ``env.unwrapped.set_record_video_wrapper(video_env)``.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

from momentum_highway.envs.rendering import draw_frame
from momentum_highway.envs.wrappers.hooks import scene_hooks


class FrozenVideoWarning(UserWarning):
    """Every frame a video writer received was the same picture: a blank or frozen video."""


class FrameWriter:
    """Writes RGB frames (H x W x 3 uint8) to an mp4 or a GIF, chosen by the file suffix."""

    def __init__(self, path: str | os.PathLike, fps: float, gif_fps: float = 10.0) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        self.is_gif = self.path.suffix.lower() == ".gif"
        if self.path.suffix.lower() not in {".gif", ".mp4"}:
            raise ValueError(f"video path must end in .mp4 or .gif (got {self.path.name!r})")
        self.stride = max(1, int(round(self.fps / gif_fps))) if self.is_gif else 1
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(f".{self.path.stem}.tmp{self.path.suffix}")
        self._frames: list[np.ndarray] = []
        self._writer = None
        self._size: tuple[int, int] | None = None
        self.n_frames = 0
        self._seen = 0
        self._first: np.ndarray | None = None
        self.changes = False  # has any frame differed from the first one?

    def _even(self, frame: np.ndarray) -> np.ndarray:
        # yuv420p needs even width and height: pad with the last row/column.
        h, w = frame.shape[:2]
        return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")

    def add(self, frame: np.ndarray) -> None:
        self._seen += 1
        frame = np.ascontiguousarray(frame[..., :3], dtype=np.uint8)
        # Every frame counts, also those a GIF's stride leaves out: one comparison until the
        # first change, none after.
        if self._first is None:
            self._first = frame.copy()
        elif not self.changes and not np.array_equal(frame, self._first):
            self.changes = True
            self._first = None
        if (self._seen - 1) % self.stride:
            return
        if self.is_gif:
            self._frames.append(frame)
        else:
            frame = self._even(frame)
            if self._writer is None:
                import imageio_ffmpeg

                self._size = (frame.shape[1], frame.shape[0])
                self._writer = imageio_ffmpeg.write_frames(
                    str(self._tmp), self._size, fps=self.fps, codec="libx264",
                    pix_fmt_out="yuv420p", macro_block_size=1, quality=7,
                    output_params=["-movflags", "+faststart", "-f", "mp4"],
                )
                self._writer.send(None)
            self._writer.send(frame)
        self.n_frames += 1

    def close(self) -> Path:
        self._warn_if_frozen()
        if self.is_gif:
            import imageio.v2 as imageio

            if not self._frames:
                raise RuntimeError("no frame was captured; nothing to write")
            imageio.mimsave(self._tmp, self._frames, format="GIF",
                            duration=1000.0 * self.stride / self.fps, loop=0)
            self._frames = []
        else:
            if self._writer is None:
                raise RuntimeError("no frame was captured; nothing to write")
            self._writer.close()
            self._writer = None
        os.replace(self._tmp, self.path)
        return self.path

    def _warn_if_frozen(self) -> None:
        if self.changes or self._first is None:
            return
        blank = bool(np.all(self._first == self._first.reshape(-1, 3)[0]))
        if self._seen < 2 and not blank:
            return  # a single picture: a still, not a frozen video
        what = "blank (one colour)" if blank else "frozen"
        warnings.warn(
            f"{self.path.name}: all {self._seen} frames received are the same picture; the "
            f"video is {what}. The renderer drew nothing new (with SDL_VIDEODRIVER=dummy, "
            "highway-env's EnvViewer draws nothing: use momentum_highway's viewers or "
            "wrappers), or the scene did not move.",
            FrozenVideoWarning, stacklevel=3)


class RecordFrames(gym.Wrapper):
    """Record every simulation frame (not only policy steps) of a highway-env env to a file.

    Works on our envs and on stock highway-env tasks alike (the frame hook of
    ``envs.wrappers.hooks``), under any SDL driver. ``fps`` defaults to the simulation
    frequency, i.e. real time.
    """

    def __init__(self, env: gym.Env, path: str | os.PathLike, fps: float | None = None,
                 gif_fps: float = 10.0) -> None:
        super().__init__(env)
        if env.render_mode != "rgb_array":
            raise ValueError("RecordFrames needs render_mode='rgb_array' "
                             f"(got {env.render_mode!r})")
        base = env.unwrapped
        fps = float(fps or base.config["simulation_frequency"])
        self.writer = FrameWriter(path, fps, gif_fps)
        self._hooks = scene_hooks(env)
        self._hooks.frame.append(self._capture)

    def _capture(self) -> None:
        self.writer.add(draw_frame(self.env))

    def reset(self, **kwargs):
        obs, info = super().reset(**kwargs)
        self._capture()
        return obs, info

    def close(self):
        if self._capture in self._hooks.frame:
            self._hooks.frame.remove(self._capture)
        path = self.writer.close() if self.writer.n_frames else None
        super().close()
        return path


def read_video(path: str | os.PathLike) -> np.ndarray:
    """Decode a video back to an array (frames, H, W, 3): for tests and thumbnails."""
    import imageio.v3 as iio

    return np.asarray(iio.imread(path, index=None))
