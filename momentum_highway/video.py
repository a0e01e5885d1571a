"""Headless video: a gymnasium wrapper that captures every simulation frame off-screen.

mp4 files are H.264 / yuv420p with the moov atom first (``+faststart``), so browsers play
them; a path ending in ``.gif`` gives an animated GIF (frames strided to ``gif_fps``).
Frames are real pictures under any SDL driver (``envs.rendering.OffscreenViewer``), and a
video whose frames are all identical (blank, or frozen) warns with [`FrozenVideoWarning`][momentum_highway.video.FrozenVideoWarning].

A video is written to a hidden temporary name in its folder (``.NAME.tmp.mp4``) and renamed
to its final name only when it is closed successfully: a run interrupted (Ctrl-C, SIGTERM, an
exception while recording) or a disk that fills up leaves no truncated video under the final
name. A failed write raises an OSError naming the video and the real reason (``No space left
on device``), never ffmpeg's "Broken pipe".

gymnasium's ``RecordVideo`` works too, with every simulation frame, once highway-env is told
about it: ``env.unwrapped.set_record_video_wrapper(video_env)``.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import tempfile
import warnings
from fractions import Fraction
from pathlib import Path

import gymnasium as gym
import numpy as np

from momentum_highway.envs.rendering import draw_frame
from momentum_highway.envs.wrappers.hooks import scene_hooks


class FrozenVideoWarning(UserWarning):
    """Every frame a video writer received was the same picture: a blank or frozen video."""


class FrameWriter:
    """Writes RGB frames (H x W x 3 uint8) to an mp4 or a GIF, chosen by the file suffix.

    The video goes to a hidden temporary name in the folder of ``path`` and gets its final
    name on a successful [`close`][momentum_highway.video.FrameWriter.close]. mp4 frames are
    padded to an even width and height (yuv420p).

    Parameters
    ----------
    path : str or os.PathLike
        The video file, ``.mp4`` or ``.gif`` (its folder is created).
    fps : float
        Frames per second of the frames given to
        [`add`][momentum_highway.video.FrameWriter.add].
    gif_fps : float, default 10.0
        Frame rate of a GIF: every ``round(fps / gif_fps)``-th frame is kept (at least every
        frame).

    Raises
    ------
    ValueError
        For a path that does not end in ``.mp4`` or ``.gif``.
    """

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
        self._proc: subprocess.Popen | None = None
        self._log = None  # ffmpeg's stderr, read when it fails
        self._size: tuple[int, int] | None = None
        self.closed = False
        self.n_frames = 0
        self._seen = 0
        self._first: np.ndarray | None = None
        self.changes = False  # has any frame differed from the first one?

    def _even(self, frame: np.ndarray) -> np.ndarray:
        # yuv420p needs even width and height: pad with the last row/column.
        h, w = frame.shape[:2]
        return np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")

    def add(self, frame: np.ndarray) -> None:
        """Append one frame (an mp4's ffmpeg starts with the first).

        Parameters
        ----------
        frame : numpy.ndarray
            H x W x 3 (or 4: the alpha is dropped) RGB, cast to uint8; every frame the same
            size.

        Raises
        ------
        RuntimeError
            When the writer is closed.
        OSError
            When ffmpeg cannot take the frame (disk full, ...): the message names the video
            and the reason, and the video is discarded.
        """
        if self.closed:
            raise RuntimeError(f"{self.path.name}: the video writer is closed")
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
            if self._proc is None:
                self._start_ffmpeg((frame.shape[1], frame.shape[0]))
            try:
                self._proc.stdin.write(frame.tobytes())
            except OSError as exc:  # ffmpeg died (disk full, ...): a broken pipe here
                raise self._failure(exc) from None
        self.n_frames += 1

    def _start_ffmpeg(self, size: tuple[int, int]) -> None:
        import imageio_ffmpeg

        self._size = size
        fps = Fraction(self.fps).limit_denominator()
        cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-nostdin", "-loglevel", "error",
               "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{size[0]}x{size[1]}",
               "-pix_fmt", "rgb24", "-r", str(fps), "-i", "-", "-an",
               "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", "15",
               "-movflags", "+faststart", "-f", "mp4", str(self._tmp)]
        self._log = tempfile.TemporaryFile()
        # Its own session: a Ctrl-C of the terminal reaches us, not ffmpeg, so the video is
        # ended (discarded) by us and never half-written by a dying ffmpeg.
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                      stderr=self._log, start_new_session=True)

    def _ffmpeg_said(self) -> str:
        if self._log is None:
            return ""
        try:
            self._log.seek(0)
            text = self._log.read().decode("utf-8", "replace")
        except OSError:
            return ""
        lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
        return lines[-1] if lines else ""

    def _failure(self, exc: BaseException | None = None) -> OSError:
        """The error of a failed write, naming the video and the real reason; the temp file
        is removed and ffmpeg stopped."""
        if self._proc is not None:
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        said = self._ffmpeg_said()
        code = getattr(exc, "errno", None)
        if "no space left" in said.lower() or code == errno.ENOSPC or _disk_full(self.path):
            code, reason = errno.ENOSPC, os.strerror(errno.ENOSPC)
        elif isinstance(exc, OSError) and code not in (None, errno.EPIPE):
            reason = exc.strerror or str(exc)
        else:
            rc = None if self._proc is None else self._proc.returncode
            reason = f"ffmpeg failed (exit code {rc})" + (f": {said}" if said else "")
            code = code if code not in (None, errno.EPIPE) else errno.EIO
        self.abort()
        return OSError(code, f"{reason} (writing the video {self.path.name})", str(self.path))

    def close(self) -> Path:
        """Finish the video and give it its final name.

        On any failure the temporary file is removed and nothing is left under the final
        name. Warns with [`FrozenVideoWarning`][momentum_highway.video.FrozenVideoWarning]
        when every frame received was the same picture.

        Returns
        -------
        pathlib.Path
            The video's path.

        Raises
        ------
        RuntimeError
            When the writer is already closed, or no frame was captured.
        OSError
            When the video cannot be written (the message names the video and the reason).
        """
        if self.closed:
            raise RuntimeError(f"{self.path.name}: the video writer is closed")
        try:
            self._warn_if_frozen()
            if self.is_gif:
                self._close_gif()
            else:
                self._close_mp4()
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self.closed = True
        return self.path

    def _close_gif(self) -> None:
        import imageio.v2 as imageio

        if not self._frames:
            raise RuntimeError("no frame was captured; nothing to write")
        try:
            imageio.mimsave(self._tmp, self._frames, format="GIF",
                            duration=1000.0 * self.stride / self.fps, loop=0)
        except OSError as exc:
            raise self._failure(exc) from None
        self._frames = []

    def _close_mp4(self) -> None:
        if self._proc is None:
            raise RuntimeError("no frame was captured; nothing to write")
        try:
            self._proc.stdin.close()
        except OSError as exc:
            raise self._failure(exc) from None
        if self._proc.wait() != 0:
            raise self._failure()
        self._proc = None
        self._close_log()

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def abort(self) -> None:
        """Stop writing and discard the video: ffmpeg is stopped, the temp file removed,
        nothing is written under the final name. Safe to call more than once."""
        self.closed = True
        self._frames = []
        proc, self._proc = self._proc, None
        if proc is not None:
            if proc.poll() is None:
                proc.kill()
            try:
                proc.stdin.close()
            except OSError:
                pass
            proc.wait()
        self._close_log()
        try:
            self._tmp.unlink(missing_ok=True)
        except OSError:
            pass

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
    ``envs.wrappers.hooks``), under any SDL driver. The video is finished by
    [`close`][momentum_highway.video.RecordFrames.close].

    Parameters
    ----------
    env : gymnasium.Env
        A highway-env env (ours or a stock task), made with ``render_mode="rgb_array"``.
    path : str or os.PathLike
        The video file, ``.mp4`` or ``.gif``.
    fps : float, optional
        Frames per second of the video; default the simulation frequency, i.e. real time.
    gif_fps : float, default 10.0
        Frame rate of a GIF (frames strided to it).

    Raises
    ------
    ValueError
        For an env whose render mode is not ``"rgb_array"``, or a path that does not end in
        ``.mp4`` or ``.gif``.

    Examples
    --------
    >>> import gymnasium as gym
    >>> import highway_env  # doctest: +SKIP
    >>> env = RecordFrames(gym.make("highway-fast-v0", render_mode="rgb_array"),
    ...                    "out/highway.mp4")  # doctest: +SKIP
    >>> obs, info = env.reset(seed=0)  # doctest: +SKIP
    >>> for _ in range(10):  # doctest: +SKIP
    ...     obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> env.close()  # doctest: +SKIP
    PosixPath('out/highway.mp4')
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
        """Reset the env and capture its first frame.

        Parameters
        ----------
        **kwargs
            Passed on to the env's ``reset`` (``seed``, ``options``).

        Returns
        -------
        tuple
            ``(observation, info)``.
        """
        obs, info = super().reset(**kwargs)
        self._capture()
        return obs, info

    def close(self):
        """Close the env and finish the video; return its path (None: no frame, or discarded).

        Closed while an exception propagates (an interrupt, SIGTERM turned into one, a failed
        run: ``env.close()`` in a ``finally``), the partial video is discarded instead: no
        truncated file is left under the final name.

        Returns
        -------
        pathlib.Path or None
            The video's path; None when no frame was captured, the video was discarded, or it
            was closed before.

        Raises
        ------
        OSError
            When the video cannot be written (as
            [`FrameWriter.close`][momentum_highway.video.FrameWriter.close]).
        """
        if self._capture in self._hooks.frame:
            self._hooks.frame.remove(self._capture)
        try:
            if self.writer.closed:
                path = None
            elif sys.exc_info()[1] is not None or not self.writer.n_frames:
                self.writer.abort()
                path = None
            else:
                path = self.writer.close()
        finally:
            super().close()
        return path


def _disk_full(path: Path) -> bool:
    try:
        st = os.statvfs(path.parent)
    except (OSError, AttributeError):
        return False
    return st.f_bavail * st.f_frsize < 64 * 1024


def read_video(path: str | os.PathLike) -> np.ndarray:
    """Decode a video back to an array: for tests and thumbnails.

    Parameters
    ----------
    path : str or os.PathLike
        An mp4 or GIF file (read with imageio).

    Returns
    -------
    numpy.ndarray
        uint8, (frames, H, W, 3); an mp4's H and W are those written (padded to even).
    """
    import imageio.v3 as iio

    return np.asarray(iio.imread(path, index=None))
