"""render_mode: rgb_array frames of the episode, a video through RecordVideo, clear errors."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import regen_env
from regen_env.env import RegenBrakingEnv
from regen_env.render import FRAME_SIZE_PX


def test_rgb_array_frames_show_the_episode_so_far() -> None:
    env = gym.make(regen_env.ENV_ID, render_mode="rgb_array", profile=3)
    assert env.metadata["render_modes"] == ["rgb_array", "human"]
    assert env.metadata["render_fps"] == 2.0  # one frame per 0.5 s control interval
    env.reset(seed=0)
    first = env.render()
    w, h = FRAME_SIZE_PX
    assert first.shape == (h, w, 3) and first.dtype == np.uint8
    env.step(np.int64(60))
    second = env.render()
    assert (second != first).mean() > 0.01  # the new step is drawn
    assert np.array_equal(env.render(), second)  # nothing new: the same frame
    env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), first)  # a new episode starts afresh



@pytest.mark.parametrize("copy_env", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))],
                         ids=["deepcopy", "pickle"])
def test_a_copy_of_an_env_that_has_rendered_draws_its_own_figure(copy_env) -> None:
    # The figure does not travel: before, the copy's band was not in its axes (deepcopy)
    # and its canvas had lost its renderer (pickle), so its next frame raised.
    env = RegenBrakingEnv(render_mode="rgb_array", profile=3)
    env.reset(seed=0)
    env.step(60)
    frame = env.render()
    twin = copy_env(env)
    np.testing.assert_array_equal(twin.render(), frame)
    env.step(30)
    twin.step(30)
    np.testing.assert_array_equal(twin.render(), env.render())
    assert twin.unwrapped._renderer._fig is not env.unwrapped._renderer._fig


def test_record_video_writes_a_video(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    env = gym.wrappers.RecordVideo(
        gym.make(regen_env.ENV_ID, render_mode="rgb_array", profile=1), str(tmp_path),
        episode_trigger=lambda k: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.int64(60))
        done = terminated or truncated
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_render_mode_errors_are_named() -> None:
    with pytest.raises(ValueError, match="render_mode: must be None or one of"):
        gym.make(regen_env.ENV_ID, render_mode="ansi")
    env = gym.make(regen_env.ENV_ID)  # no render mode: None, with Gymnasium's warning
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.unwrapped.render() is None
    raw = regen_env.env.RegenBrakingEnv(render_mode="rgb_array")
    with pytest.raises(gym.error.ResetNeeded):
        raw.render()


def test_the_reset_frame_draws_its_one_point() -> None:
    # The frame after reset() (one point per series) used to be empty axes.
    from regen_env.render import EpisodeRenderer

    renderer = EpisodeRenderer()
    renderer.reset("one point")
    blank = renderer.frame()
    renderer.add(time_s=0.0, pedal_mm=30.0, demand_knm=1.0, front_em_knm=0.5,
                 rear_em_knm=0.3, friction_knm=0.2, beta=0.6, beta_lo=0.4, beta_hi=0.8,
                 speed_mps=20.0, battery_kj=0.0)
    frame = renderer.frame()
    beta_blue = np.array([0, 114, 178])  # the beta line's colour

    def blue_pixels(img: np.ndarray) -> int:
        return int((np.abs(img.astype(int) - beta_blue).sum(axis=2) < 30).sum())

    assert blue_pixels(frame) > blue_pixels(blank) + 20
