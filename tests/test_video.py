"""Videos are rendered off-screen, under any SDL driver, and decoded back."""

import json
import os
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import momentum_highway  # noqa: F401
from momentum_highway.video import FrameWriter, FrozenVideoWarning, RecordFrames, read_video


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_recorded_video_decodes_with_expected_frames(tmp_path, suffix):
    path = tmp_path / f"scene{suffix}"
    env = gym.make("momentum-overtake-v0", render_mode="rgb_array",
                   config={"duration": 3, "simulation_frequency": 10})
    env = RecordFrames(env, path)
    env.reset(seed=0)
    done = False
    while not done:
        *_, term, trunc, _ = env.step(0)
        done = term or trunc
    assert env.close() == path
    frames = read_video(path)
    cfg = env.unwrapped.config
    # One frame at reset plus one per simulation frame: 1 + 3 s * 10 Hz; GIF keeps 1 in 1.
    assert frames.shape[0] == 31
    assert frames.shape[1:3] == (cfg["screen_height"], cfg["screen_width"])
    assert frames[..., :3].std() > 10


def test_mp4_is_h264(tmp_path):
    import imageio_ffmpeg

    path = tmp_path / "x.mp4"
    w = FrameWriter(path, fps=10)
    for k in range(12):
        w.add(np.full((31, 41, 3), 20 * k, np.uint8))  # odd size is padded to even
    w.close()
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert meta["codec"] == "h264"
    assert tuple(meta["size"]) == (42, 32)
    assert sum(1 for _ in reader) == 12


def test_record_frames_needs_rgb_array(tmp_path):
    env = gym.make("momentum-overtake-v0")
    with pytest.raises(ValueError, match="rgb_array"):
        RecordFrames(env, tmp_path / "v.mp4")
    with pytest.raises(ValueError, match=".mp4 or .gif"):
        FrameWriter(tmp_path / "v.avi", fps=10)


# --- frames that are real pictures, under every SDL driver ----------------------------------

def test_writer_warns_when_every_frame_is_the_same(tmp_path):
    frame = np.full((20, 30, 3), 90, np.uint8)
    for suffix in (".mp4", ".gif"):
        w = FrameWriter(tmp_path / f"blank{suffix}", fps=10)
        for _ in range(5):
            w.add(frame)
        with pytest.warns(FrozenVideoWarning, match="all 5 frames .* blank"):
            w.close()
    still = np.random.default_rng(0).integers(0, 255, (20, 30, 3), dtype=np.uint8)
    w = FrameWriter(tmp_path / "frozen.mp4", fps=10)
    for _ in range(3):
        w.add(still)
    with pytest.warns(FrozenVideoWarning, match="frozen"):
        w.close()


def test_writer_is_quiet_when_frames_change(tmp_path):
    w = FrameWriter(tmp_path / "moving.gif", fps=10)
    for k in range(4):
        w.add(np.full((20, 30, 3), 40 * k, np.uint8))
    with warnings.catch_warnings():
        warnings.simplefilter("error", FrozenVideoWarning)
        w.close()


def test_record_video_gets_every_simulation_frame(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = gym.make("momentum-overtake-v0", render_mode="rgb_array",
                   config={"duration": 3, "simulation_frequency": 10})
    video = RecordVideo(env, str(tmp_path), episode_trigger=lambda _: True)
    env.unwrapped.set_record_video_wrapper(video)
    video.reset(seed=0)
    counts = []
    for _ in range(2):
        before = len(video.recorded_frames)
        video.step(0)
        counts.append(len(video.recorded_frames) - before)
    assert counts == [10, 10]  # simulation_frequency frames per 1 Hz policy step
    frames = np.asarray(video.recorded_frames)
    assert all(not np.array_equal(a, b) for a, b in zip(frames[:-1], frames[1:], strict=True))
    video.close()


# One fresh interpreter per SDL driver: pygame keeps the driver it was first initialised with.
_DRIVER_SCRIPT = r"""
import json, sys, warnings
import gymnasium as gym
import highway_env
import numpy as np
import momentum_highway
from gymnasium.wrappers import RecordVideo
from momentum_highway.envs.wrappers import MassAssignment
from momentum_highway.video import FrameWriter, FrozenVideoWarning, RecordFrames, read_video

out, stats = sys.argv[1], {}

def describe(frames):
    frames = np.asarray(frames)[..., :3].astype(int)
    moving = np.any(frames[1:] != frames[:-1], axis=(1, 2, 3))
    return {"n": len(frames), "min_std": float(frames.reshape(len(frames), -1).std(1).min()),
            "moving_share": float(moving.mean())}

def run(env, steps=None):
    env.reset(seed=0)
    done, k = False, 0
    while not done and (steps is None or k < steps):
        *_, term, trunc, _ = env.step(1)
        done, k = term or trunc, k + 1

for suffix in ("mp4", "gif"):
    env = RecordFrames(gym.make("momentum-overtake-v0", render_mode="rgb_array",
                                config={"duration": 5}), f"{out}/overtake.{suffix}")
    run(env)
    stats[f"overtake_{suffix}"] = describe(read_video(env.close()))

env = gym.make("momentum-overtake-v0", render_mode="rgb_array", config={"duration": 2})
video = RecordVideo(env, f"{out}/rv", episode_trigger=lambda _: True)
env.unwrapped.set_record_video_wrapper(video)
run(video)
stats["record_video"] = describe(video.recorded_frames)
video.close()

env = RecordFrames(MassAssignment(gym.make("highway-fast-v0", render_mode="rgb_array")),
                   f"{out}/highway.mp4")
run(env, steps=3)
stats["stock_wrapped"] = describe(read_video(env.close()))

# A stock env with highway-env's own viewer, none of ours: under dummy it draws nothing,
# and the writer must say so.
plain = gym.make("highway-fast-v0", render_mode="rgb_array")
plain.reset(seed=0)
writer = FrameWriter(f"{out}/plain.mp4", fps=5)
for _ in range(3):
    plain.step(1)
    writer.add(plain.render())
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    writer.close()
stats["plain_warned"] = any(issubclass(w.category, FrozenVideoWarning) for w in caught)
import os
stats["driver"] = os.environ.get("SDL_VIDEODRIVER")
print(json.dumps(stats))
"""


@pytest.mark.parametrize("driver", ["dummy", None])
def test_videos_are_real_pictures_under_each_driver(tmp_path, driver):
    # No DISPLAY either: without a driver the package must then pick "offscreen" itself.
    env = {k: v for k, v in os.environ.items() if k not in ("SDL_VIDEODRIVER", "DISPLAY")}
    if driver is not None:
        env["SDL_VIDEODRIVER"] = driver
    proc = subprocess.run([sys.executable, "-c", _DRIVER_SCRIPT, str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads(proc.stdout.strip().splitlines()[-1])
    # Overtake at 15 Hz for 5 s: 1 + 75 frames; the GIF keeps every other one (10 fps).
    assert stats["overtake_mp4"]["n"] == 76 and stats["overtake_gif"]["n"] == 38
    assert stats["record_video"]["n"] == 1 + 2 * 15  # 2 policy steps of 15 frames
    assert stats["stock_wrapped"]["n"] == 1 + 3 * 5  # highway-fast-v0 runs at 5 Hz
    for key in ("overtake_mp4", "overtake_gif", "record_video", "stock_wrapped"):
        assert stats[key]["min_std"] > 10, key  # no uniform (blank) frame
        assert stats[key]["moving_share"] > 0.9, key  # and the picture moves
    if driver == "dummy":
        assert stats["plain_warned"]  # highway-env's own viewer is blank there: never silently
    else:
        assert stats["driver"] == "offscreen"  # chosen by momentum_highway without a display


# --- no video under its final name unless it is complete ------------------------------------

def _overtake_cmd(out, *extra):
    return [sys.executable, "-m", "momentum_highway.cli", "overtake", "--out", str(out),
            "--duration", "20", *extra]


def _decodes_whole(path, n_frames):
    return read_video(path).shape[0] == n_frames


@pytest.mark.parametrize("how", ["SIGINT-group", "SIGTERM"])
def test_interrupted_overtake_leaves_no_truncated_video(tmp_path, how):
    import signal
    import time

    out = tmp_path / "out"
    final, tmp = out / "overtake_hgv_car.mp4", out / ".overtake_hgv_car.tmp.mp4"
    # A terminal's Ctrl-C reaches the whole process group; `kill` reaches one pid.
    proc = subprocess.Popen(_overtake_cmd(out), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while not tmp.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None and tmp.exists(), "the video never started"
    time.sleep(1.0)  # mid-video: frames are being written
    assert not final.exists()
    if how == "SIGINT-group":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == {"SIGINT-group": 130, "SIGTERM": 143}[how], err
    assert "interrupted by" in err and "Traceback" not in err
    # Nothing under the final name (nor the temp file); the folder it made is gone.
    assert not final.exists() and not tmp.exists()


def _can_mount_tmpfs(where) -> bool:
    probe = subprocess.run(["unshare", "-rm", "sh", "-c",
                            f"mount -t tmpfs -o size=64k tmpfs {where}"],
                           capture_output=True, timeout=30)
    return probe.returncode == 0


def test_full_disk_names_the_real_error_and_leaves_no_video(tmp_path):
    """ENOSPC on a real (tiny) filesystem: a private tmpfs of 100 kB in a user namespace."""
    import shutil

    small = tmp_path / "small"
    small.mkdir()
    if shutil.which("unshare") is None or not _can_mount_tmpfs(small):
        pytest.skip("cannot mount a private tmpfs here (unshare -rm)")
    script = (f"mount -t tmpfs -o size=100k tmpfs {small} || exit 99; "
              + " ".join(_overtake_cmd(tmp_path / "out", "--video", str(small / "v.mp4")))
              + f"; echo rc=$?; ls -A {small}")
    proc = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert "rc=2" in lines, proc.stdout + proc.stderr
    assert lines[-1] == "rc=2"  # `ls -A` printed nothing: no v.mp4, no temp file
    err = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert err == [f"momentum-highway overtake: error: {small / 'v.mp4'}: No space left on "
                   "device (writing the video v.mp4)"], proc.stderr
    assert "Broken pipe" not in proc.stderr


def test_writer_abort_and_failed_close_leave_nothing(tmp_path):
    w = FrameWriter(tmp_path / "a.mp4", fps=10)
    for k in range(5):
        w.add(np.full((20, 30, 3), 40 * k, np.uint8))
    w.abort()
    assert sorted(os.listdir(tmp_path)) == []
    # A recorder closed while an exception propagates (env.close() in a finally) discards.
    env = RecordFrames(gym.make("momentum-overtake-v0", render_mode="rgb_array",
                                config={"duration": 3}), tmp_path / "b.mp4")
    with pytest.raises(KeyboardInterrupt):
        try:
            env.reset(seed=0)
            env.step(0)
            raise KeyboardInterrupt
        finally:
            assert env.close() is None
    assert sorted(os.listdir(tmp_path)) == []


_X11_SCRIPT = r"""
import json, sys, warnings
import gymnasium as gym
import numpy as np
import momentum_highway
from momentum_highway.envs.rendering import DisplayUnavailable, open_display
from momentum_highway.envs.wrappers import MassAssignment
from momentum_highway.video import RecordFrames, read_video

out, stats = sys.argv[1], {}
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for name, env in (("overtake", gym.make("momentum-overtake-v0", render_mode="rgb_array",
                                             config={"duration": 2})),
                      ("stock", MassAssignment(gym.make("highway-fast-v0",
                                                        render_mode="rgb_array")))):
        env = RecordFrames(env, f"{out}/{name}.mp4")
        env.reset(seed=0)
        for _ in range(2):
            env.step(1)
        frames = read_video(env.close())[..., :3].astype(int)
        stats[name] = float(frames.reshape(len(frames), -1).std(1).min())
stats["warnings"] = sorted({str(w.message) for w in caught if "SDL_VIDEODRIVER" in str(w.message)})
import pygame
pygame.display.quit()
try:
    open_display(offscreen=False)
    stats["human"] = "opened"
except DisplayUnavailable as exc:
    stats["human"] = str(exc)
print(json.dumps(stats))
"""


def test_a_driver_that_cannot_open_falls_back_to_offscreen(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["SDL_VIDEODRIVER"] = "x11"
    proc = subprocess.run([sys.executable, "-c", _X11_SCRIPT, str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    stats = json.loads(proc.stdout.strip().splitlines()[-1])
    assert stats["overtake"] > 10 and stats["stock"] > 10  # real pictures
    assert stats["warnings"] == ["SDL_VIDEODRIVER=x11 cannot open (x11 not available); "
                                 "drawing off-screen with the offscreen driver instead"]
    assert "\n" not in stats["human"] and stats["human"].startswith(
        "SDL_VIDEODRIVER=x11 cannot open a display (x11 not available); render_mode='human'")
