"""Frames, videos and comparisons (formation_env.render, evaluate --video, baselines.compare)."""

import glob
import os
import re
import warnings

import gymnasium
import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

import formation_env
from baselines import compare as cmp
from baselines import evaluate as ev
from baselines.registry import make_policy
from formation_env import render as R
from formation_env.scenarios import make_config
from formation_env.vector import FormationVectorEnv

SMALL = R.RenderOptions(width=200, side_height=60, font_size=8)


def _fly(env, policy, steps, render=False):
    """Step a ParallelEnv with ``policy``; returns the core states and (with ``render``) the frames."""
    obs, _ = env.reset(seed=5)
    states, frames = [env.core.state.copy()], [env.render()] if render else []
    for _ in range(steps):
        obs, *_ = env.step(policy(obs))
        states.append(env.core.state.copy())
        if render:
            frames.append(env.render())
    return states, frames


def _frame_count(path):
    with imageio.get_reader(path) as r:
        return r.count_frames(), r.get_data(0).shape


# ------------------------------------------------------------------------------------------ frames
def test_frame_size_dtype_and_determinism():
    env = formation_env.parallel_env("paper_obstacle", render_mode="rgb_array")
    assert R.frame_shape(env.config) == (460, 640, 3)  # 640 x 12/22 m -> 350, plus the 110 px side view
    assert R.frame_shape(env.config, R.RenderOptions(side_view=False)) == (350, 640, 3)
    assert R.frame_shape(env.config, SMALL) == (110 + 60, 200, 3)
    policy = make_policy("apf", env)
    _, a = _fly(env, policy, 6, render=True)
    env2 = formation_env.parallel_env("paper_obstacle", render_mode="rgb_array")
    _, b = _fly(env2, policy, 6, render=True)
    for fa, fb in zip(a, b):
        assert fa.shape == (460, 640, 3) and fa.dtype == np.uint8 and fa.flags.c_contiguous
        assert np.array_equal(fa, fb)
    assert not np.array_equal(a[0], a[-1])  # time, positions and trails moved
    env2.reset(seed=6)  # another seed, another start
    assert not np.array_equal(env2.render(), a[0])


def test_frame_shows_quadrotors_in_their_colours_at_their_positions():
    opts = R.RenderOptions(
        width=1100, side_view=False, show_metrics=False, show_legend=False, show_velocity=False, label_agents_up_to=0
    )
    env = formation_env.parallel_env("paper_open", render_mode="rgb_array", render_options=opts)
    env.reset(seed=0)
    frame = env.render()
    (x0, x1), (_, y1), _ = env.config.bounds.as_array()
    s = 1100 / (x1 - x0)
    for i, (x, y) in enumerate(env.core.state[0, :, :2]):
        col, row = int((x - x0) * s), int((y1 - y) * s)
        # Left of the centre (the heading tick points along +x at yaw 0): the disc's fill.
        assert np.abs(frame[row, col - 2].astype(int) - R.PALETTE[i]).max() < 30, i
    env_obst = formation_env.parallel_env("paper_obstacle", render_mode="rgb_array", render_options=opts)
    env_obst.reset(seed=0)
    f = env_obst.render()
    x, y, r = env_obst.core.obstacles[0, 0]
    assert (f[int((y1 - y) * s), int((x - x0) * s)] == (90, 90, 90)).all()  # the obstacle's centre


def test_options_change_what_is_drawn():
    env = formation_env.parallel_env("paper_obstacle", render_mode="rgb_array", render_options=SMALL)
    env.reset(seed=1)
    base = env.render()
    for change in (
        dict(show_sensing=True),
        dict(label_agents_up_to=0),
        dict(show_legend=False),
        dict(title="APF + PD"),
        dict(background=(250, 250, 240)),
        dict(resample="box"),
    ):
        env.render_options = SMALL.replace(**change)
        f = env.render()
        assert f.shape == base.shape and not np.array_equal(f, base), change


def test_hundreds_of_quadrotors():
    env = formation_env.parallel_env(
        "paper_open",
        render_mode="rgb_array",
        render_options=SMALL,
        num_agents=256,
        formation="grid",
        formation_spacing=1.0,
        start="slots",
        bounds=dict(x=(-12.0, 36.0), y=(-12.0, 12.0), z=(0.0, 4.0)),
    )
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == R.frame_shape(env.config, SMALL) == (100 + 60, 200, 3)
    # All ten palette colours show (each quadrotor's disc keeps its colour even when small).
    near = [np.abs(frame.astype(int) - c).max(axis=-1).min() for c in R.PALETTE]
    assert max(near) < 40


@pytest.mark.parametrize(
    "bad, field",
    [
        (dict(width=63), "width"),
        (dict(width=301), "width"),
        (dict(supersample=0), "supersample"),
        (dict(supersample=1.5), "supersample"),
        (dict(side_height=10), "side_height"),
        (dict(trail_seconds=-1), "trail_seconds"),
        (dict(velocity_seconds=float("inf")), "velocity_seconds"),
        (dict(background=(300, 0, 0)), "background"),
        (dict(obstacle="grey"), "obstacle"),
        (dict(palette=()), "palette"),
        (dict(palette=[(1, 2)]), "palette[0]"),
        (dict(resample="cubic"), "resample"),
        (dict(show_legend="yes"), "show_legend"),
        (dict(font_size=2), "font_size"),
    ],
)
def test_bad_render_options_raise(bad, field):
    with pytest.raises(ValueError, match=re.escape(f"RenderOptions.{field} = ") + ".* is invalid; valid"):
        R.RenderOptions(**bad)


def test_bad_render_options_at_the_env():
    with pytest.raises(ValueError, match=r"unknown render option\(s\) \['widht'\]; valid: \['width'"):
        formation_env.parallel_env(render_mode="rgb_array", render_options={"widht": 100})
    with pytest.raises(ValueError, match="RenderOptions.width = 7"):
        gymnasium.make("formation_env/Formation-v0", render_mode="rgb_array", render_options={"width": 7})
    with pytest.raises(TypeError, match="render_options must be a RenderOptions, a dict or None, got int"):
        formation_env.parallel_env(render_options=3)
    assert R.as_render_options({"width": 320}).width == 320


def test_vector_env_frames_and_fps():
    envs = FormationVectorEnv(
        2, "paper_obstacle", render_mode="rgb_array", render_options=SMALL, action_type="thrust_torque"
    )
    envs.reset(seed=0)
    frames = envs.render()
    assert frames.shape == (2, 170, 200, 3) and frames.dtype == np.uint8
    assert envs.metadata["render_fps"] == pytest.approx(50.0)  # 1 / agent_dt for raw thrust and torques


def test_human_mode_draws_into_a_matplotlib_figure_without_a_window():
    import matplotlib

    assert matplotlib.get_backend().lower() == "agg"  # tests/conftest.py: no window opens
    env = formation_env.parallel_env("paper_open", render_mode="human", render_options=SMALL)
    env.reset(seed=0)  # renders once
    assert env.render() is None
    shown = env._viewer.im.get_array()
    assert shown.shape == (170, 200, 3)
    env.close()
    assert env._viewer is None


# ----------------------------------------------------------------- rendering never changes the simulation
def test_rendering_does_not_change_the_trajectory():
    plain = formation_env.parallel_env("paper_obstacle")
    drawn = formation_env.parallel_env("paper_obstacle", render_mode="rgb_array", render_options=SMALL)
    policy = make_policy("apf", plain)
    a, _ = _fly(plain, policy, 40)
    b, frames = _fly(drawn, policy, 40, render=True)
    assert len(frames) == 41
    for sa, sb in zip(a, b):
        assert np.array_equal(sa, sb)  # bit for bit


def test_evaluate_video_leaves_scores_unchanged_and_writes_one_video_per_episode(tmp_path):
    kw = dict(episode_seconds=3.0)
    plain = ev.evaluate("apf", "paper_obstacle", 3, seed=2, **kw)
    res = ev.evaluate(
        "apf", "paper_obstacle", 3, seed=2, video_dir=str(tmp_path), video_episodes=2, render_options=SMALL, **kw
    )
    assert res["episodes"] == plain["episodes"]
    assert [v["seed"] for v in res["videos"]] == [2, 3]
    assert sorted(os.listdir(tmp_path)) == ["apf_paper_obstacle_seed2.mp4", "apf_paper_obstacle_seed3.mp4"]
    for v, ep in zip(res["videos"], res["episodes"]):
        assert v["frames"] == ep["length"] + 1 == 31
        assert _frame_count(v["path"]) == (31, (170, 200, 3))


def test_recorder_frames_match_the_env_frames():
    """The evaluate recorder draws, from the batch, what the PettingZoo env of the same seed draws."""
    cfg = make_config("paper_obstacle", episode_seconds=1.0)
    frames = R.FrameList()
    rec = R.EpisodeRecorder({11: frames}, SMALL)
    ev.run_episodes(make_policy("apf", cfg), cfg, [10, 11, 12], recorder=rec)
    env = formation_env.parallel_env(
        "paper_obstacle", render_mode="rgb_array", render_options=SMALL, episode_seconds=1.0
    )
    policy = make_policy("apf", env)
    obs, _ = env.reset(seed=11)
    mine = [env.render()]
    while env.agents:
        obs, *_ = env.step(policy(obs))
        mine.append(env.render())
    assert len(frames) == len(mine) == 11
    for a, b in zip(frames, mine):
        assert np.array_equal(a, b)


def test_recorder_frame_dt_samples_episode_time():
    cfg = make_config("paper_obstacle", episode_seconds=2.0)
    frames = R.FrameList()
    ev.run_episodes(make_policy("apf", cfg), cfg, [0], recorder=R.EpisodeRecorder({0: frames}, SMALL, frame_dt=0.3))
    assert len(frames) == 8  # t = 0, 0.3, ..., 1.8 and the last step at 2.0
    with pytest.raises(ValueError, match="frame_dt = 0"):
        R.EpisodeRecorder({}, frame_dt=0)


# ------------------------------------------------------------------------------------------- videos
def test_record_episode_writes_an_mp4_with_a_frame_per_step(tmp_path):
    env = formation_env.parallel_env(
        "paper_obstacle", render_mode="rgb_array", render_options=SMALL, episode_seconds=2.0
    )
    path = str(tmp_path / "ep.mp4")
    n = R.record_episode(env, make_policy("apf", env), path, seed=0)
    assert n == 21  # the reset and 20 steps of 0.1 s
    assert _frame_count(path) == (21, (170, 200, 3))
    with imageio.get_reader(path) as r:
        assert r.get_meta_data()["fps"] == pytest.approx(10.0)
    with pytest.raises(ValueError, match="render_mode='rgb_array', got None"):
        R.record_episode(formation_env.parallel_env(), make_policy("apf", env), path)


def test_record_episode_gymnasium_env_and_gif(tmp_path):
    env = gymnasium.make(
        "formation_env/Formation-v0",
        scenario="paper_obstacle",
        render_mode="rgb_array",
        render_options=SMALL,
        episode_seconds=1.0,
    )
    path = str(tmp_path / "ep.gif")
    n = R.record_episode(env, lambda obs: np.zeros(env.action_space.shape, np.float32), path, seed=0)
    assert n == 11
    with Image.open(path) as im:
        assert im.n_frames == 11 and im.size == (200, 170)
        im.seek(5)
        assert np.asarray(im.convert("RGB")).shape == (170, 200, 3)


def test_gif_fallback_without_ffmpeg(tmp_path, monkeypatch):
    monkeypatch.setattr(R, "ffmpeg_available", lambda: False)
    with pytest.warns(RuntimeWarning, match="ffmpeg not found.*writing GIF"):
        w = R.VideoWriter(str(tmp_path / "v.mp4"), 10)
    frames = [np.full((20, 30, 3), k * 20, np.uint8) for k in range(5)]
    for f in frames:
        w.append(f)
    assert w.close() == str(tmp_path / "v.gif") and w.fallback and not os.path.exists(tmp_path / "v.mp4")
    with Image.open(w.path) as im:
        assert im.n_frames == 5


def test_gif_round_trip_is_faithful(tmp_path):
    """Unchanged pixels are written as transparent: the decoded frames are still the frames."""
    env = formation_env.parallel_env("paper_obstacle", render_mode="rgb_array", render_options=SMALL)
    _, frames = _fly(env, make_policy("apf", env), 5, render=True)
    path = R.save_gif(frames, str(tmp_path / "f.gif"), 10, colors=200)
    with Image.open(path) as im:
        for k, f in enumerate(frames):
            im.seek(k)
            # Only the palette's rounding: every pixel within a few levels, most exact.
            err = np.abs(np.asarray(im.convert("RGB")).astype(int) - f).max(axis=-1)
            assert np.percentile(err, 99) <= 24 and np.mean(err) < 4, k


def test_video_writer_checks_its_input(tmp_path):
    with pytest.raises(ValueError, match=r"must end in one of \['.mp4', '.gif'\]"):
        R.VideoWriter(str(tmp_path / "v.avi"), 10)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        R.VideoWriter(str(tmp_path / "no" / "v.mp4"), 10)
    with pytest.raises(ValueError, match="fps = 0"):
        R.VideoWriter(str(tmp_path / "v.mp4"), 0)
    w = R.VideoWriter(str(tmp_path / "v.mp4"), 10)
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        w.append(np.zeros((8, 8, 3), np.float32))
    w.append(np.zeros((9, 11, 3), np.uint8))  # odd sizes are padded for H.264
    with pytest.raises(ValueError, match="has shape"):
        w.append(np.zeros((10, 12, 3), np.uint8))
    w.close()
    assert _frame_count(w.path) == (1, (10, 12, 3))


def test_gymnasium_record_video(tmp_path):
    env = gymnasium.make(
        "formation_env/Formation-v0",
        scenario="paper_obstacle",
        render_mode="rgb_array",
        render_options=SMALL,
        episode_seconds=1.5,
    )
    assert env.metadata["render_fps"] == pytest.approx(10.0)  # 1 / agent_dt
    env = gymnasium.wrappers.RecordVideo(
        env, str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True
    )
    env.reset(seed=0)
    steps = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        while True:
            *_, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
            steps += 1
            if term or trunc:
                break
    env.close()
    videos = glob.glob(str(tmp_path / "videos" / "*.mp4"))
    assert len(videos) == 1 and steps == 15
    n, shape = _frame_count(videos[0])
    assert n == steps + 1 and shape == (170, 200, 3)
    with imageio.get_reader(videos[0]) as r:
        assert r.get_meta_data()["fps"] == pytest.approx(10.0)


# --------------------------------------------------------------------------------------- the CLIs
@pytest.mark.parametrize(
    "args, message",
    [
        (["--video-episodes", "2"], "--video-episodes needs --video DIR"),
        (["--video", "{tmp}", "--video-episodes", "0"], r"--video-episodes must be from 1 to --episodes \(3\), got 0"),
        (["--video", "{tmp}", "--video-episodes", "4"], r"--video-episodes must be from 1 to --episodes \(3\), got 4"),
        (["--video", "{tmp}/file.txt"], "exists and is not a folder"),
    ],
)
def test_evaluate_video_arguments_checked_up_front(tmp_path, capsys, args, message):
    (tmp_path / "file.txt").write_text("")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    with pytest.raises(SystemExit) as e:
        ev.main(["--episodes", "3", "--no-progress"] + args)
    assert e.value.code == 2
    assert re.search(message, capsys.readouterr().err)
    assert os.listdir(tmp_path) == ["file.txt"]  # nothing flown, nothing written


def test_compare_side_by_side(tmp_path):
    out = str(tmp_path / "c.gif")
    res = cmp.compare(["apf", "pd"], "paper_obstacle", 3, out, width=160, episode_seconds=2.0)
    # Frames every speed / fps = 0.2 s from 0 to 2 s, and a second (10 frames) on the last one.
    assert res["frames"] == 11 + 10 and res["path"] == out and res["bytes"] == os.path.getsize(out)
    assert [e["seed"] for e in res["episodes"]] == [3, 3]
    with Image.open(out) as im:
        h = R.frame_shape(make_config("paper_obstacle"), R.RenderOptions(width=160, side_height=70))[0]
        assert im.size[0] == 2 * 160 + 6 and im.size[1] > h  # two panels, 6 px apart, under a header
        assert im.n_frames == 11  # Pillow merges the held (identical) frames into the last, shown 1.1 s
        im.seek(10)
        assert im.info["duration"] == 1100
    mp4 = cmp.compare(
        ["apf", "pd"], "paper_obstacle", 3, str(tmp_path / "c.mp4"), width=160, speed=1.0, episode_seconds=1.0
    )
    assert mp4["frames"] == 11 + 10 and _frame_count(mp4["path"])[0] == 21


def test_compare_cli_rejects_bad_arguments(tmp_path, capsys):
    for args, message in (
        (["--policies", "apf"], "needs at least two"),
        (["--policies", "apf,magic"], "unknown policy 'magic'"),
        (["--policies", "apf,nowhere.zip"], "saved model 'nowhere.zip' not found"),
        (["--policies", "apf,pd", "--labels", "a"], "2 policies need 2 labels"),
        (["--policies", "apf,pd", "--width", "99"], "--width must be an even number"),
        (["--policies", "apf,pd", "--colors", "300"], "--colors must be from 2 to 255"),
    ):
        with pytest.raises(SystemExit):
            cmp.main(args + ["--out", str(tmp_path / "x.gif")])
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cmp.main(["--policies", "apf,pd", "--out", str(tmp_path / "x.avi")])
    assert "must end in .gif or .mp4" in capsys.readouterr().err


def test_record_episode_rejects_an_aec_env(tmp_path):
    env = formation_env.env("paper_obstacle", render_mode="rgb_array", render_options=SMALL)
    with pytest.raises(TypeError, match="takes a PettingZoo ParallelEnv or a Gymnasium env"):
        R.record_episode(env, lambda o: o, str(tmp_path / "x.mp4"), seed=0)
