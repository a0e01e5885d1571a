"""Videos are rendered off-screen and decoded back."""

import gymnasium as gym
import numpy as np
import pytest

import momentum_highway  # noqa: F401
from momentum_highway.video import FrameWriter, RecordFrames, read_video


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
