"""Measured step responses of the PD cascade with the default gains (the table in docs/control.md).

python -m baselines.step_response
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from baselines import cli
from formation_env.simulate import step_response_metrics


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table; takes no arguments (an unknown one exits with status 2, one line on stderr)."""
    cli.ArgumentParser(prog="python -m baselines.step_response", description=__doc__.split("\n\n")[0]).parse_args(argv)
    print("step responses from hover at z = 1 m, 1 m steps, default gains (continuous-time PD, RK4 at 5 ms)")
    print(
        f"{'loop':6s} {'rise 10-90% (s)':>16s} {'overshoot (%)':>14s} {'settling 2% (s)':>16s} {'max tilt (deg)':>15s}"
    )
    for name, r in step_response_metrics().items():
        print(
            f"{name:6s} {r['rise_time']:16.3f} {100 * r['overshoot']:14.2f} {r['settling_time']:16.3f} "
            f"{r['max_tilt_deg']:15.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
