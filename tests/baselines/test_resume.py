"""Resumable training: a run killed part-way continues from its last good checkpoint to the same end."""

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
import zipfile

import pytest
import torch

from baselines.sb3_policy import load_model
from baselines.train_sb3 import list_checkpoints, main, read_checkpoint

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # tests/<layer>/ is two below
# 6 slots (2 formations of 3), rollouts of 96 transitions, 6-second episodes (short evaluations):
# an evaluation at 402, a checkpoint at 672 (the first rollout start past 600), the end at 1,536.
RUN = [
    "--algo",
    "ppo",
    "--scenario",
    "train_mix",
    "--timesteps",
    "1500",
    "--num-envs",
    "2",
    "--seed",
    "3",
    "--eval-every",
    "400",
    "--eval-episodes",
    "2",
    "--eval-scenarios",
    "wall",
    "--checkpoint-every",
    "600",
    "--env",
    '{"episode_seconds": 6}',
    "--hyper",
    '{"n_steps": 16, "batch_size": 96, "n_epochs": 2}',
    "--no-progress",
]


def params(path):
    return load_model(path)[0].policy.state_dict()


def same_params(a, b):
    pa, pb = params(a), params(b)
    return pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)


def kill_after_first_checkpoint(out, timeout=300.0):
    """Start the run in a subprocess; SIGKILL it as soon as its first checkpoint is on disk."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "baselines.train_sb3", *RUN, "--out", str(out)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + timeout  # a cap against a hung test, not a speed assertion
    try:
        while not list_checkpoints(str(out)) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before its first checkpoint was seen"


def test_a_killed_run_resumes_to_the_uninterrupted_end(tmp_path, capsys):
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    kill_after_first_checkpoint(killed)
    assert not (killed / "model.json").exists()  # stopped part-way
    (first,) = list_checkpoints(str(killed))
    before = read_checkpoint(first)
    assert before["num_timesteps"] == 672 and [r["timesteps"] for r in before["history"]] == [402]
    assert (killed / "best_model.zip").exists()

    # A save killed mid-write leaves a temporary file; a copy cut short is not a checkpoint.
    ckpts = killed / "checkpoints"
    (ckpts / ".step_000000001000.ckpt.x1y2z3.tmp").write_bytes(b"PK\x03\x04 half a checkpoint")
    data = open(first, "rb").read()
    (ckpts / "step_000000000999.ckpt").write_bytes(data[: len(data) // 2])

    capsys.readouterr()
    assert main(["--resume", str(killed), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "skipping" in err and "step_000000000999.ckpt" in err and "truncated or corrupt" in err
    assert "from step_000000000672.ckpt" in err

    assert main([*RUN, "--out", str(whole)]) == 0
    mk, mw = (json.loads((d / "model.json").read_text()) for d in (killed, whole))
    assert mk["timesteps"] == mw["timesteps"] == 1536
    assert mk["eval_history"][:1] == before["history"]
    assert [r["timesteps"] for r in mk["eval_history"]] == [402, 804, 1200, 1536]
    assert mk["eval_history"] == mw["eval_history"]
    assert [s["from_timesteps"] for s in mk["sessions"]] == [0, 672]
    assert same_params(killed / "model.zip", whole / "model.zip")  # the same run, to the bit
    assert same_params(killed / "best_model.zip", whole / "best_model.zip")
    assert json.loads((killed / "best_model.json").read_text())["selected_score"] == max(
        r["score"] for r in mk["eval_history"]
    )

    # Settings come from the run: a flag that differs is refused, one that agrees is not.
    with pytest.raises(SystemExit) as e:
        main(["--resume", str(killed), "--timesteps", "3000", "--no-progress"])
    assert e.value.code == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--timesteps 3000 conflicts" in line and "1500" in line
    with pytest.raises(SystemExit):
        main(["--resume", str(killed), "--hyper", '{"n_steps": 32}'])
    assert "--hyper" in capsys.readouterr().err
    assert main(["--resume", str(killed), "--timesteps", "1500", "--seed", "3", "--no-progress"]) == 0
    assert "nothing to resume" in capsys.readouterr().err  # the run is complete
    # A new run is not started over a run's checkpoints.
    with pytest.raises(SystemExit):
        main([*RUN, "--out", str(killed)])
    assert "--resume" in capsys.readouterr().err.splitlines()[-1]


def test_sac_resumes_with_its_replay_buffer(tmp_path):
    """An off-policy run: the replay buffer (filled to 100 of its 130 rows at the checkpoint, full before the end)
    and the random generators come back with the model."""
    run = [
        "--algo",
        "sac",
        "--scenario",
        "paper_obstacle",
        "--timesteps",
        "480",
        "--num-envs",
        "1",
        "--seed",
        "1",
        "--eval-every",
        "0",
        "--eval-scenarios",
        "",
        "--checkpoint-every",
        "150",
        "--env",
        '{"episode_seconds": 6}',
        "--no-progress",
        "--hyper",
        '{"learning_starts": 60, "buffer_size": 390, "batch_size": 32}',
    ]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main([*run, "--out", str(whole)]) == 0
    steps = [read_checkpoint(p)["num_timesteps"] for p in list_checkpoints(str(whole))]
    assert steps == [480, 450, 300, 150]
    with zipfile.ZipFile(list_checkpoints(str(whole))[2]) as z:  # at 300 of 390: 100 rows of 130 filled
        assert "replay_buffer.pkl" in z.namelist()
        assert pickle.loads(z.read("replay_buffer.pkl")).observations.shape[0] == 100  # stored without empty rows
    # As if killed after the checkpoint at 300: that one and those before it are all that is left.
    shutil.copytree(whole, cut)
    for p in list_checkpoints(str(cut))[:2]:
        os.remove(p)
    os.remove(cut / "model.json")
    assert main(["--resume", str(cut), "--no-progress"]) == 0
    assert json.loads((cut / "model.json").read_text())["timesteps"] == 480
    assert same_params(cut / "model.zip", whole / "model.zip")


def test_resume_refuses_a_run_without_a_checkpoint_that_loads(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--resume", str(tmp_path / "nowhere")])
    assert "--resume" in capsys.readouterr().err
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "step_000000000096.ckpt").write_bytes(b"not a zip")
    with pytest.raises(SystemExit) as e:
        main(["--resume", str(tmp_path)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "skipping" in err and "no checkpoint that loads" in err and "Traceback" not in err


def test_a_save_killed_mid_write_leaves_the_old_file(tmp_path):
    """SIGKILL while a file is being written: the old file stays whole, a temporary file is all that is left."""
    from baselines.atomic import atomic_write

    (tmp_path / "checkpoints").mkdir()
    target = tmp_path / "checkpoints" / "step_000000000096.ckpt"
    target.write_bytes(b"old and whole")
    marker = tmp_path / "writing"
    code = (
        "import sys, time, pathlib; from baselines.atomic import atomic_write\n"
        "def w(f):\n    f.write(b'new but '); f.flush(); pathlib.Path(sys.argv[2]).touch(); time.sleep(600)\n"
        "atomic_write(sys.argv[1], w)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(target), str(marker)], cwd=ROOT)
    deadline = time.monotonic() + 120.0
    try:
        while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert marker.exists() and target.read_bytes() == b"old and whole"
    (tmp,) = [p for p in target.parent.iterdir() if p.name.endswith(".tmp")]
    assert tmp.name.startswith(".step_000000000096.ckpt.") and tmp.read_bytes() == b"new but "
    assert list_checkpoints(str(tmp_path)) == [str(target)]  # the temporary file is not taken for a checkpoint
    with pytest.raises(RuntimeError):  # a write that fails leaves the old file and no temporary one
        atomic_write(target, lambda f: (f.write(b"half"), (_ for _ in ()).throw(RuntimeError("disk full"))))
    assert target.read_bytes() == b"old and whole"
    assert sorted(p.name for p in target.parent.iterdir()) == sorted([target.name, tmp.name])


def test_a_mixed_run_resumes_to_the_same_end(tmp_path):
    # Formations of 3 and of 6 (--mix): the environments mid-episode are restored part by part.
    mixed = [*RUN[: RUN.index("--timesteps")], "--mix", "families_mix_n6:1", *RUN[RUN.index("--timesteps") :]]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main([*mixed, "--out", str(whole)]) == 0
    shutil.copytree(whole, cut)
    states = {path: read_checkpoint(path) for path in list_checkpoints(str(cut))}
    first = min(states, key=lambda p: states[p]["num_timesteps"])
    assert len(states) > 1 and not states[first]["complete"]
    assert states[first]["settings"]["mix"] == [["families_mix_n6", 1]]
    for path in states:  # back to the first checkpoint, as if killed just after it
        if path != first:
            os.remove(path)
    for name in ("model.zip", "model.json", "model.obs_norm.npz"):
        os.remove(cut / name)
    assert main(["--resume", str(cut), "--no-progress"]) == 0
    mw, mc = (json.loads((d / "model.json").read_text()) for d in (whole, cut))
    assert mc["slots"] == mw["slots"] == 2 * 3 + 6 and mc["timesteps"] == mw["timesteps"]
    assert mc["eval_history"] == mw["eval_history"]
    assert same_params(cut / "model.zip", whole / "model.zip")
