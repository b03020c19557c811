"""A stable-baselines3 VecEnv with one slot per (environment, agent): parameter sharing, no SuperSuit.

    from stable_baselines3 import PPO
    from formation_env.sb3 import make_vec_env

    venv = make_vec_env(num_envs=16, scenario="paper_obstacle")   # 16 formations x 3 quadrotors = 48 slots
    PPO("MlpPolicy", venv).learn(100_000)

Formations of several sizes train side by side through :func:`make_mixed_vec_env` (a
:class:`MixedVecEnv` of one such VecEnv per size, their slots one after the other).

Slot ``k`` is agent ``k % N`` of environment ``k // N``; every slot sees its agent's own
observation and acts for it, so one policy drives every quadrotor. SB3 semantics: the env resets
in the same step (the observation returned for a finished slot is its next episode's first),
``info["terminal_observation"]`` holds the last observation, ``info["TimeLimit.truncated"]`` says
whether the end was a time limit (so SB3 bootstraps). At the end of an environment's episode its
slots also get ``info["formation_episode"]``, the metrics of ``baselines.evaluate`` (and, with a
noisy sensing model, ``info["formation_randomisation"]``, the episode's noise levels). The info dicts
of slots that did not end in a step are shared and read-only (writing to one raises; copy it).

For a centralised critic, ``critic_state=True`` appends the environment's global state
(``FormationCore.global_state``, the PettingZoo env's ``state()``) to every slot's observation:
entries ``[:actor_dim]`` are the agent's own observation, the rest the state of its formation.
An actor must read only the first ``actor_dim`` entries (``baselines.sb3_critic``'s policy does),
so that it flies on its own observation at run time.

What a crashed agent's slot does while its teammates fly on, ``dead_agent=``:

* ``"absorb"`` (default): the slot's episode ends (``done``, terminated, ``terminal_observation``
  its last real observation). Until its environment's episode ends, the slot sits in an
  absorbing state: zero observation, zero reward, ``done=False``, ``info["active"] = False``; the
  teammates fly on as in the PettingZoo env. When the environment's episode ends, the slot gets
  ``done=True`` (terminal, not truncated: the absorbing state is worth zero) and starts afresh with
  the others. (PettingZoo adapters call this "black death".)
* ``"reset"``: the environment's episode ends when any agent's does: the agent that crashed is
  terminated, its teammates are truncated (``TimeLimit.truncated = True``, so SB3 bootstraps
  their values), and the environment resets. Every transition is a real one.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from formation_env import validation as V
from formation_env.core import FormationCore
from formation_env.infos import EPISODE_KEY, RANDOMISATION_KEY
from formation_env.render import core_frame
from formation_env.scenarios import make_config
from formation_env.vector import check_batch_actions

DEAD_AGENT_MODES = ("absorb", "reset")


class _SharedInfo(dict):
    """An info dict shared by many slots, hence read-only: copy it (``dict(info)``) to change it."""

    def _read_only(self, *args: Any, **kwargs: Any):
        raise TypeError("this info dict is shared by the slots that did not end and is read-only; copy it first")

    __setitem__ = __delitem__ = update = setdefault = pop = popitem = clear = _read_only

    def copy(self) -> dict:
        return dict(self)

    def __deepcopy__(self, memo) -> dict:
        return dict(self)

    def __reduce__(self):
        return (dict, (dict(self),))


_EMPTY_INFO = _SharedInfo()
_DORMANT_INFO = _SharedInfo(active=False)


def _seed_or_fresh(seed: int | None) -> int:
    """``seed`` checked, or a fresh one from the OS's entropy for ``None``."""
    checked = V.seed(seed)
    return int(np.random.default_rng().integers(0, 2**31 - 1)) if checked is None else checked


class AgentSlot:
    """What ``get_attr``, ``set_attr`` and ``env_method`` reach for one slot of the VecEnv."""

    def __init__(self, vec: FormationVecEnv, env_index: int, agent_index: int):
        self._vec = vec
        self.env_index = env_index
        self.agent_index = agent_index
        self.agent = f"quad_{agent_index}"
        self.render_mode = vec._render_mode

    @property
    def config(self):
        return self._vec.config

    @property
    def active(self) -> bool:
        """Whether this slot's agent is flying."""
        return bool(self._vec.core.alive[self.env_index, self.agent_index])

    def episode_metrics(self) -> dict[str, float]:
        """The metrics of this slot's environment's episode so far."""
        return self._vec.core.episode_metrics(self.env_index)

    def render(self) -> NDArray[np.uint8]:
        return core_frame(self._vec.core, self.env_index)


class FormationVecEnv(VecEnv):
    """``num_envs`` formations of ``N`` quadrotors as ``num_envs * N`` SB3 slots (see the module docstring)."""

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | None = None,
        dead_agent: str = "absorb",
        render_mode: str | None = None,
        critic_state: bool = False,
        **config: Any,
    ):
        if dead_agent not in DEAD_AGENT_MODES:
            raise ValueError(f"unknown dead_agent {dead_agent!r}; valid: {list(DEAD_AGENT_MODES)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: ['rgb_array'] or None")
        if not isinstance(critic_state, (bool, np.bool_)):
            raise TypeError(f"critic_state must be True or False, got {critic_state!r}")
        self.config = make_config(scenario, **config)
        self.core = FormationCore(self.config, num_envs)
        self.dead_agent = dead_agent
        self._render_mode = render_mode
        self.num_formations = num_envs
        self.agents_per_env = n = self.config.num_agents
        self._slots = [AgentSlot(self, b, i) for b in range(num_envs) for i in range(n)]
        low, high = self.core.layout.bounds()
        self.actor_dim = low.shape[0]  # a slot's first entries: its agent's own observation
        self.critic_state = bool(critic_state)
        if self.critic_state:
            wide = np.full(self.core.state_dim, 1e4, dtype=np.float32)  # global_state's clip
            low, high = np.concatenate([low, -wide]), np.concatenate([high, wide])
        super().__init__(
            num_envs * n,
            spaces.Box(low, high, dtype=np.float32),
            spaces.Box(-1.0, 1.0, (self.core.action_dim,), dtype=np.float32),
        )
        self._actions: NDArray | None = None

    # ------------------------------------------------------------- reset/step
    def reset(self) -> NDArray[np.float32]:
        seeds = [self._seeds[b * self.agents_per_env] for b in range(self.num_formations)]
        obs = self.core.reset(seeds=seeds)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        flat = obs.reshape(self.num_envs, -1)
        return np.concatenate([flat, self._slot_states()], axis=1) if self.critic_state else flat

    def _slot_states(self) -> NDArray[np.float32]:
        """Every slot's formation's global state as it is now (slots, S), for ``critic_state``."""
        return np.repeat(self.core.global_state(), self.agents_per_env, axis=0)

    def step_async(self, actions: NDArray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        a = check_batch_actions(self._actions, (self.num_envs, self.core.action_dim))
        self._actions = None
        return self._step(a)

    def _step(self, a: NDArray[np.float64]):
        """:meth:`step_wait` of the checked actions ``a`` (slots, A)."""
        b, n = self.num_formations, self.agents_per_env
        r = self.core.step(a.reshape(b, n, -1))
        obs = r.obs.reshape(self.num_envs, -1)
        rewards = r.reward.reshape(-1).astype(np.float32)
        ended = r.terminated.reshape(-1)  # slots whose agent's episode ended in this step
        if self.dead_agent == "reset":
            env_done = r.done | r.terminated.any(axis=1)
            slot_env_done = np.repeat(env_done, n)
            dones = slot_env_done
            truncated = slot_env_done & ~ended
            dormant = None
        else:
            env_done = r.done
            slot_env_done = np.repeat(env_done, n)
            dones = ended | slot_env_done
            truncated = slot_env_done & r.active.reshape(-1) & ~ended & np.repeat(r.truncated, n)
            dormant = ~self.core.alive.reshape(-1) & ~slot_env_done  # incl. the slots that end now
        # Slots that did not end share read-only info dicts: no per-slot allocation in the hot loop.
        infos: list[dict[str, Any]] = [_EMPTY_INFO] * self.num_envs
        if dormant is not None:
            for k in np.flatnonzero(dormant).tolist():
                infos[k] = _DORMANT_INFO
        # The core's observation of an agent already out of the episode is zeros: the absorbing one.
        done_idx = np.flatnonzero(dones)
        terminal = obs[done_idx]  # a copy (fancy indexing): its rows stay as they are now
        if self.critic_state and done_idx.size:  # with the state of the episode's end, before any reset
            terminal = np.concatenate([terminal, self._slot_states()[done_idx]], axis=1)
        for j, k in enumerate(done_idx.tolist()):
            info = {"terminal_observation": terminal[j], "TimeLimit.truncated": bool(truncated[k])}
            if dormant is not None and dormant[k]:
                info["active"] = False
            infos[k] = info
        if dormant is not None:
            just_ended = ended & ~slot_env_done
            if just_ended.any():
                obs[just_ended] = 0.0
        if env_done.any():
            ended_envs = np.flatnonzero(env_done)
            for e, metrics in zip(ended_envs.tolist(), self.core.episode_metrics_of(ended_envs)):
                drawn = self.core.randomisation(e)
                for k in range(e * n, (e + 1) * n):
                    infos[k][EPISODE_KEY] = metrics
                    if drawn:
                        infos[k][RANDOMISATION_KEY] = drawn
            # The reset rows replace theirs in these observations (the terminal ones are copied above).
            obs = self.core.reset(mask=env_done, in_place=True).reshape(self.num_envs, -1)
        if self.critic_state:
            state = self._slot_states()  # after the resets: the state every slot's next action sees
            if dormant is not None:
                state[dormant] = 0.0  # an absorbing slot observes zeros, its formation's state too
            obs = np.concatenate([obs, state], axis=1)
        return obs, rewards, dones, infos

    # -------------------------------------------------------------- seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next reset: environment ``b`` gets ``seed + b`` (all its slots report it)."""
        seed = _seed_or_fresh(seed)
        self._seeds = [seed + k // self.agents_per_env for k in range(self.num_envs)]
        return self._seeds

    # ------------------------------------------------------- attribute access
    def _targets(self, indices) -> list[AgentSlot]:
        return [self._slots[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(s, attr_name) for s in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for s in self._targets(indices):
            setattr(s, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(s, method_name)(*method_args, **method_kwargs) for s in self._targets(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[NDArray[np.uint8] | None]:
        if self._render_mode != "rgb_array":
            return [None] * self.num_envs
        frames = [core_frame(self.core, b) for b in range(self.num_formations)]
        return [frames[k // self.agents_per_env] for k in range(self.num_envs)]

    def close(self) -> None:
        pass


class MixedVecEnv(VecEnv):
    """Formations of several sizes as one VecEnv: ``parts``, :class:`FormationVecEnv` s whose
    observation and action spaces are the same (the observed neighbour and obstacle slots fixed,
    e.g. ``num_neighbors=2``), their slots one after the other. SB3 needs a fixed number of slots
    and one space; a core flies one agent count, so formations of 3, 6 and 12 quadrotors train one
    shared policy side by side as parts. Seeded, part ``p``'s formation ``b`` gets ``seed`` plus
    ``b`` plus the formations of the parts before it: every formation its own seed."""

    def __init__(self, parts: Sequence[FormationVecEnv]):
        self.parts = list(parts)
        if not self.parts:
            raise ValueError("MixedVecEnv needs at least one part, got none")
        first = self.parts[0]
        for k, part in enumerate(self.parts[1:], 1):
            for name in ("observation_space", "action_space"):
                if getattr(part, name) != getattr(first, name):
                    raise ValueError(
                        f"MixedVecEnv part {k} ({part.agents_per_env} agents) has {name} {getattr(part, name)}, "
                        f"part 0 ({first.agents_per_env} agents) {getattr(first, name)}: the parts need one space "
                        "(set num_neighbors and num_obstacles_observed alike)"
                    )
        self._bounds = np.cumsum([0] + [p.num_envs for p in self.parts])
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)
        self._actions: NDArray | None = None

    def reset(self) -> NDArray[np.float32]:
        obs = np.concatenate([p.reset() for p in self.parts])
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: NDArray) -> None:
        self._actions = check_batch_actions(actions, (self.num_envs, self.parts[0].core.action_dim))

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        a, self._actions = self._actions, None
        obs, rewards, dones, infos = [], [], [], []
        for p, lo, hi in zip(self.parts, self._bounds[:-1], self._bounds[1:]):
            o, r, d, i = p._step(a[lo:hi])  # checked above, as a whole
            obs.append(o)
            rewards.append(r)
            dones.append(d)
            infos += i
        return np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones), infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        seed = _seed_or_fresh(seed)
        out: list[int | None] = []
        formations = 0
        for p in self.parts:
            out += p.seed(seed + formations)
            formations += p.num_formations
        return out

    def _split(self, indices) -> list[tuple[FormationVecEnv, list[int]]]:
        """The parts that ``indices`` reach, each with its own slot indices, in slot order."""
        out: list[tuple[FormationVecEnv, list[int]]] = []
        for k in self._get_indices(indices):
            p = int(np.searchsorted(self._bounds, k, side="right")) - 1
            if not out or out[-1][0] is not self.parts[p]:
                out.append((self.parts[p], []))
            out[-1][1].append(k - int(self._bounds[p]))
        return out

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [v for p, ks in self._split(indices) for v in p.get_attr(attr_name, ks)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for p, ks in self._split(indices):
            p.set_attr(attr_name, value, ks)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [
            v
            for p, ks in self._split(indices)
            for v in p.env_method(method_name, *method_args, indices=ks, **method_kwargs)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[NDArray[np.uint8] | None]:
        return [im for p in self.parts for im in p.get_images()]

    def close(self) -> None:
        for p in self.parts:
            p.close()


def make_vec_env(
    num_envs: int = 1,
    scenario: str | None = None,
    dead_agent: str = "absorb",
    critic_state: bool = False,
    **config: Any,
) -> FormationVecEnv:
    """An SB3 VecEnv of ``num_envs`` formations (``num_envs * N`` slots) of ``scenario`` with ``config``
    overrides; ``critic_state``: every slot's observation followed by its formation's global state."""
    return FormationVecEnv(num_envs, scenario, dead_agent=dead_agent, critic_state=critic_state, **config)


def make_mixed_vec_env(parts: Sequence[tuple[str, int]], dead_agent: str = "absorb", **config: Any) -> MixedVecEnv:
    """A :class:`MixedVecEnv` of ``parts``, ``(scenario, formations)`` pairs (e.g. ``[("train_traps", 32),
    ("forest_6", 8), ("forest_n12", 4)]``, with ``num_neighbors=2``), each with the same ``config`` overrides."""
    built = []
    for k, part in enumerate(parts):
        if not (isinstance(part, (tuple, list)) and len(part) == 2 and isinstance(part[0], str)):
            raise ValueError(f"make_mixed_vec_env parts[{k}] must be a (scenario, formations) pair, got {part!r}")
        scenario, formations = part
        n = V.integer(f"parts[{k}] formations", formations, 1, None, what="a positive integer")
        built.append(FormationVecEnv(n, scenario, dead_agent=dead_agent, **config))
    return MixedVecEnv(built)
