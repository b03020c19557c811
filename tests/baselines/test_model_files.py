"""Saved model files: written atomically, and every broken part named by one clear error on load."""

import json
import os
import shutil

import numpy as np
import pytest

from baselines import evaluate as ev
from baselines.sb3_policy import (
    ModelFileError,
    ModelFileNotFoundError,
    SB3Policy,
    load_meta,
    load_model,
    meta_path,
    norm_path,
    save_model,
    write_meta,
)
from baselines.train_sb3 import ENV_DEFAULTS
from formation_env import make_config


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """An untrained PPO model saved by save_model: zip, obs_norm.npz and JSON with digests."""
    from stable_baselines3 import PPO

    from formation_env.sb3 import make_vec_env

    venv = make_vec_env(1, "paper_obstacle", **ENV_DEFAULTS)
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=24, seed=0, device="cpu", policy_kwargs=dict(net_arch=[8]))
    d = venv.observation_space.shape[0]
    path = str(tmp_path_factory.mktemp("model") / "tiny.zip")
    save_model(model, path, {"algo": "ppo", "env": dict(ENV_DEFAULTS)}, obs_norm=(np.full(d, 0.5), np.full(d, 2.0)))
    return path


@pytest.fixture
def model(saved, tmp_path, copy_model):
    """A fresh copy of the saved model's three files, to break."""
    return copy_model(saved, tmp_path / "m.zip")


def rewrite_meta(path, **changes):
    meta = json.loads(open(meta_path(path)).read())
    meta.update(changes)
    for k in [k for k, v in changes.items() if v is None]:
        del meta[k]
    with open(meta_path(path), "w") as f:
        json.dump(meta, f)


def write_npz(path, **arrays):
    with open(norm_path(path), "wb") as f:
        np.savez(f, **arrays)
    write_meta(path, {k: v for k, v in json.loads(open(meta_path(path)).read()).items() if k != "files"})


def test_save_writes_three_files_with_digests_and_no_temporaries(saved):
    meta, files = load_meta(saved), os.listdir(os.path.dirname(saved))
    assert sorted(files) == ["tiny.json", "tiny.obs_norm.npz", "tiny.zip"]
    assert meta["files"]["model"]["bytes"] == os.path.getsize(saved) and len(meta["files"]["model"]["sha256"]) == 64
    m, meta, (mean, var) = load_model(saved)
    assert meta["algo"] == "ppo" and mean.shape == m.observation_space.shape and np.all(var == 2.0)
    assert oct(os.stat(saved).st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_truncated_zip_is_named(model):
    data = open(model, "rb").read()
    open(model, "wb").write(data[: len(data) // 2])
    with pytest.raises(ModelFileError, match=r"m\.zip: not a readable zip, truncated or corrupt"):
        load_model(model)


def test_a_corrupt_zip_is_named(model):
    data = bytearray(open(model, "rb").read())
    i = data.index(b"policy.pth") + 200  # inside the stored weights
    data[i : i + 64] = bytes(64)
    open(model, "wb").write(bytes(data))
    with pytest.raises(ModelFileError, match=r"m\.zip: (corrupt zip|not a readable zip)"):
        load_model(model)


def test_a_zip_of_another_save_is_named(model, saved, tmp_path):
    other = str(tmp_path / "other.zip")
    from stable_baselines3 import PPO

    PPO.load(saved, device="cpu").save(other)  # a valid model, but not the bytes its JSON records
    shutil.copy(other, model)
    with pytest.raises(ModelFileError, match=r"m\.zip: does not match the size and sha256"):
        load_model(model)


@pytest.mark.parametrize(
    "case, match",
    [
        ("missing", r"has no .*m\.json"),
        ("not json", r"m\.json: not valid JSON"),
        ("a list", r"m\.json: must hold a JSON object"),
        ("no algo", r"m\.json: no 'algo'"),
        ("no env", r"m\.json: no 'env'"),
        ("env not a dict", r"m\.json: 'env' must be an object"),
        ("unknown algo", r"m\.json: unknown algo 'dqn'"),
        ("wrong algo", r"m\.json: names algo 'sac' but .*m\.zip holds a PPO model"),
    ],
)
def test_a_broken_json_is_named(model, case, match):
    if case == "missing":
        os.remove(meta_path(model))
    elif case == "not json":
        open(meta_path(model), "w").write('{"algo": "ppo", ')
    elif case == "a list":
        open(meta_path(model), "w").write("[1, 2]")
    else:
        rewrite_meta(
            model,
            **{
                "no algo": {"algo": None},
                "no env": {"env": None},
                "env not a dict": {"env": [1]},
                "unknown algo": {"algo": "dqn"},
                "wrong algo": {"algo": "sac"},
            }[case],
        )
    with pytest.raises(ModelFileError, match=match) as e:
        load_model(model)
    assert isinstance(e.value, ValueError)
    assert isinstance(e.value, FileNotFoundError) == (case == "missing")


@pytest.mark.parametrize(
    "arrays, match",
    [
        (lambda d: dict(mean=np.zeros(5), var=np.ones(5)), r"mean has shape \(5,\) but the model observes \({d},\)"),
        (lambda d: dict(mean=np.zeros(d)), r"holds \['mean'\]; expected exactly \['mean', 'var'\]"),
        (
            lambda d: dict(mean=np.zeros(d), var=np.ones(d), std=np.ones(d)),
            r"holds \['mean', 'std', 'var'\]; expected exactly",
        ),
        (lambda d: dict(mean=np.r_[np.nan, np.zeros(d - 1)], var=np.ones(d)), r"mean must be finite"),
        (lambda d: dict(mean=np.zeros(d), var=np.r_[np.inf, np.ones(d - 1)]), r"var must be finite"),
        (lambda d: dict(mean=np.zeros(d), var=-np.ones(d)), r"var has negative entries"),
    ],
)
def test_broken_normalisation_statistics_are_named(model, arrays, match):
    with np.load(norm_path(model)) as z:
        d = z["mean"].shape[0]
    write_npz(model, **arrays(d))  # digests re-recorded: the content check itself must catch it
    with pytest.raises(ModelFileError, match=r"m\.obs_norm\.npz: " + match.format(d=d)):
        load_model(model)


def test_an_unreadable_or_stale_npz_is_named(model):
    with np.load(norm_path(model)) as z:
        d = z["mean"].shape[0]
    np.savez(norm_path(model), mean=np.zeros(d), var=np.ones(d))  # valid, but not the recorded bytes
    with pytest.raises(ModelFileError, match=r"m\.obs_norm\.npz: does not match"):
        load_model(model)
    open(norm_path(model), "wb").write(b"garbage")
    with pytest.raises(ModelFileError, match=r"m\.obs_norm\.npz: not a readable \.npz"):
        load_model(model)
    os.remove(norm_path(model))  # the JSON lists it
    with pytest.raises(ModelFileNotFoundError, match=r"m\.obs_norm\.npz: missing"):
        load_model(model)


def test_the_shipped_model_loads_and_a_broken_copy_is_named(tmp_path, shipped_model, copy_model):
    """The shipped model's JSON records its files' digests; a model saved before the JSON did (the
    shipped one without them) loads as before, its parts still checked."""
    m, meta, (mean, _) = load_model(shipped_model)
    assert set(meta["files"]) == {"model", "obs_norm"} and mean.shape == m.observation_space.shape == (66,)
    path = copy_model(shipped_model, tmp_path / "shipped.zip", files=None)
    assert np.array_equal(load_model(path)[2][0], mean)
    np.savez(norm_path(path), mean=np.zeros(3), var=np.ones(3))
    with pytest.raises(ModelFileError, match=r"shipped\.obs_norm\.npz: mean has shape \(3,\)"):
        SB3Policy(path, make_config("paper_obstacle", **meta["env"]))


def test_evaluate_reports_a_broken_model_in_one_line(model, capsys):
    rewrite_meta(model, algo="sac")
    # An expected failure: one line on stderr and exit status 1 (baselines.cli.run), no traceback.
    assert ev.main(["--policy", model, "--scenario", "wall", "--episodes", "1", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "m.json: names algo 'sac'" in err
