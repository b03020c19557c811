"""Same seed, same bits, across commits: a digest of every registered scenario's numbers.

    python bench/seed_hash.py --out before.json          # on one commit
    python bench/seed_hash.py --out after.json --compare before.json   # on another

For every registered scenario, plain, with the realistic sensing plus one agent step of action
latency, and with that sensing's levels randomised per episode: 4 environments reset from seeds
11-14, 40 agent steps of seeded random actions (rotor-level actions at 0.3 of their range), the
environments whose episode ended reset in turn with and without seeds, then a masked reset of
two. The digest covers the states, rotor speeds, observations, rewards and every reset's
observations, and the drawn vehicle parameters and wind levels. A change that should keep the
numbers (a faster kernel, a compiled reset) keeps every digest; ``--compare`` prints the ones that
differ and exits 1 if any does. Digests are of this machine's floating point: compare two commits
on one machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys

import numpy as np

VARIANTS = ("plain", "realistic", "levels")


def config(name: str, variant: str):
    from formation_env.scenarios import make_config
    from formation_env.scenarios.sensing import REALISTIC

    if variant == "plain":
        return make_config(name)
    if variant == "realistic":
        return make_config(name, sensing=dataclasses.replace(REALISTIC, action_latency=1))
    return make_config(name, sensing=dataclasses.replace(REALISTIC, level_range=(0.5, 1.5)))


def digest(cfg, steps: int = 40) -> str:
    """The digest of ``steps`` seeded random steps of 4 environments of ``cfg`` (see the module)."""
    from formation_env.core import FormationCore

    core = FormationCore(cfg, 4)
    h = hashlib.sha256(core.reset(seeds=[11, 12, 13, 14]).tobytes())
    actions = np.random.default_rng(5)
    scale = 0.3 if cfg.action.rotor_level else 1.0
    for t in range(steps):
        r = core.step(actions.uniform(-1, 1, (4, cfg.num_agents, core.action_dim)) * scale)
        for part in (core.state, r.obs, r.reward):
            h.update(part.tobytes())
        if core.rotor_level is not None:
            h.update(core.rotor_level.speeds.tobytes())
        if r.done.any():
            seeds = None if t % 2 else [100 + t] * int(r.done.sum())
            h.update(core.reset(mask=r.done, seeds=seeds).tobytes())
    h.update(core.reset(mask=np.array([True, False, True, False])).tobytes())
    h.update(core.state.tobytes())
    if core.rotor_level is not None:
        h.update(core.rotor_level.physics.tobytes())
        h.update(core.rotor_level.wind_factors.tobytes())
    return h.hexdigest()[:16]


def main(argv=None) -> int:
    from formation_env.scenarios import scenario_names

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="JSON file of the digests (scenario/variant -> digest)")
    ap.add_argument("--compare", default=None, help="an earlier --out to compare with")
    args = ap.parse_args(argv)
    out = {f"{name}/{v}": digest(config(name, v)) for name in scenario_names() for v in VARIANTS}
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
    print(f"{len(out)} digests written to {args.out}")
    if args.compare is None:
        return 0
    with open(args.compare) as f:
        before = json.load(f)
    differ = sorted(k for k in set(before) | set(out) if before.get(k) != out.get(k))
    print(f"{len(differ)} of {len(out)} differ from {args.compare}" + "".join(f"\n  {k}" for k in differ))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
