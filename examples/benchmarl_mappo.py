"""BenchMARL: MAPPO on a custom task wrapping the ParallelEnv.

    python examples/benchmarl_mappo.py --frames 3000       # in .venv-benchmarl (make compat)

The task builds TorchRL's ``PettingZooWrapper`` over
``FlatInfo(formation_env.parallel_env(..., agent_set="fixed"))`` with ``done_on_any=False``: the
episode lasts until every quadrotor's has ended, every agent is in every step (an ended one is
a placeholder with zero observation and reward, ``info["active"] = False``), and the env's
metrics are in the collected data as ``("quad", "info", "formation_episode/success")``, ...,
non-zero in the step that ends an episode. BenchMARL 1.5 pins ``torchrl<0.12``, hence its own
environment.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from collections.abc import Callable
from pathlib import Path

from benchmarl.algorithms import MappoConfig
from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models.mlp import MlpConfig
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper

import formation_env
from formation_env.wrappers import FlatInfo


class FormationTaskClass(TaskClass):
    """``config``: ``scenario`` and any ParallelEnv config override (e.g. ``episode_seconds``)."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None, device) -> Callable[[], EnvBase]:
        config = dict(self.config)
        scenario = config.pop("scenario", "paper_obstacle")
        return lambda: PettingZooWrapper(
            FlatInfo(formation_env.parallel_env(scenario, agent_set="fixed", **config)),
            done_on_any=False,
            use_mask=False,
            return_state=True,
            seed=seed,
            device=device,
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return env.unwrapped.core.max_steps if hasattr(env, "unwrapped") else env._env.core.max_steps

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _only(self, env: EnvBase, keep: str) -> Composite:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._only(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite:
        return self._only(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "formation_env"


class FormationTask(Task):
    """The formation task (one member: its config chooses the scenario)."""

    FORMATION = None

    @staticmethod
    def associated_class():
        return FormationTaskClass


class Episodes(Callback):
    """The env's metrics of every episode that ends in a collected batch, and the training losses."""

    def __init__(self):
        super().__init__()
        self.episodes: list[dict] = []
        self.losses: list[float] = []

    def on_batch_collected(self, batch) -> None:
        ended = batch.get(("next", "done")).reshape(-1)
        info = batch.get(("next", "quad", "info")).reshape(len(ended), -1)  # (steps, agents)
        for k in ended.nonzero().reshape(-1).tolist():
            self.episodes.append(
                {
                    key.split("/", 1)[1]: float(info[k][key][0])
                    for key in info.keys()
                    if key.startswith("formation_episode/")
                }
            )

    def on_train_end(self, training_td, group: str) -> None:
        for key in ("loss_objective", "loss_critic", "loss_entropy"):
            if key in training_td.keys():
                self.losses.extend(training_td.get(key).reshape(-1).tolist())


def train(
    frames: int = 3000,
    frames_per_batch: int = 1000,
    scenario: str = "paper_obstacle",
    episode_seconds: float = 10.0,
    seed: int = 0,
    out: str | None = None,
) -> dict:
    task = FormationTask.FORMATION.get_task(config={"scenario": scenario, "episode_seconds": episode_seconds})
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = frames
    cfg.on_policy_collected_frames_per_batch = frames_per_batch
    cfg.on_policy_n_envs_per_worker = 1
    cfg.on_policy_n_minibatch_iters = 2
    cfg.on_policy_minibatch_size = 250
    cfg.evaluation = False
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.create_json = False
    cfg.checkpoint_at_end = False
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    with tempfile.TemporaryDirectory() as tmp:
        cfg.save_folder = str(Path(out or tmp).resolve())
        Path(cfg.save_folder).mkdir(parents=True, exist_ok=True)
        cb = Episodes()
        exp = Experiment(
            task=task,
            algorithm_config=MappoConfig.get_from_yaml(),
            model_config=MlpConfig.get_from_yaml(),
            critic_model_config=MlpConfig.get_from_yaml(),
            seed=seed,
            config=cfg,
            callbacks=[cb],
        )
        exp.run()
    return {"losses": cb.losses, "episodes": cb.episodes, "frames": frames}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--scenario", default="paper_obstacle")
    ap.add_argument("--out", help="BenchMARL's output folder (csv logs); default a temporary one")
    args = ap.parse_args()
    res = train(args.frames, scenario=args.scenario, out=args.out)
    ok = all(math.isfinite(v) for v in res["losses"])
    print(f"{res['frames']} frames, {len(res['episodes'])} episodes, losses finite: {ok}")


if __name__ == "__main__":
    main()
