"""What passes between the parts of the compiled step: named records and the constants that
name their rows and bits.

The records are namedtuples of arrays and scalars, which numba takes as arguments and reads by
field name in compiled code; the row and bit constants are module globals, which numba folds in
as compile-time constants.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

# ---------------------------------------------------------------- command modes
# How an agent's action (n, A) becomes the command the integrator holds (see integrate.py).
RAW = 0  # u1..u4 (N, N·m) as given
THRUST_TORQUE = 1  # u = offset + clip(a, -1, 1) * scale
POSITION = 2  # setpoint p0 + clip(a, -1, 1) * scale, flown by the PD cascade
SETPOINT = 3  # the full setpoint [x, y, z, vx, vy, vz, psi], flown by the PD cascade
ROTOR_SPEED = 4  # rotor-level airframes only: rotor speed commands offset + clip(a, -1, 1) * scale

# ------------------------------------------------- rows of Rotors.params (airframes.RotorParams)
ROTOR_ARM = 0  # m
ROTOR_THRUST_LIN = 1  # N/(rad/s)
ROTOR_THRUST_QUAD = 2  # N/(rad/s)^2
ROTOR_TORQUE_RATIO = 3  # m
ROTOR_TAU = 4  # s
ROTOR_SPEED_MIN = 5  # rad/s
ROTOR_SPEED_MAX = 6  # rad/s
ROTOR_DRAG_XY = 7  # N s/m
ROTOR_DRAG_Z = 8  # N s/m
ROTOR_LEAD = 9  # motor_tau / speed_loop_tau, the cascade's rotor-speed loop gain
ROTOR_ROWS = 10

# ------------------------------- rows of Rotors.physics: each agent's physical parameters (n, PHYS_ROWS)
# The values the rigid body, the rotors and the drag are integrated with (the nominal ones, or the
# episode's draws of formation_env.randomisation); the controller reads Vehicle and Rotors.params.
PHYS_MASS = 0  # kg
PHYS_IXX = 1  # kg m^2
PHYS_IYY = 2
PHYS_IZZ = 3
PHYS_THRUST_LIN = 4  # N/(rad/s)
PHYS_THRUST_QUAD = 5  # N/(rad/s)^2
PHYS_TORQUE_RATIO = 6  # m
PHYS_TAU = 7  # s
PHYS_DRAG_XY = 8  # N s/m
PHYS_DRAG_Z = 9  # N s/m
PHYS_ROWS = 10

# ------------------------------------------------------------- end-flag bits
FLAG_OBSTACLE = 1  # hit an obstacle
FLAG_AGENT = 2  # touched another quadrotor
FLAG_CRASH = 4  # hit the ground or flipped
FLAG_OUT_OF_BOUNDS = 8  # left the bounds
FLAGS_COLLIDED = FLAG_OBSTACLE | FLAG_AGENT
FLAGS_CRASHED = FLAG_CRASH | FLAG_OUT_OF_BOUNDS

# ----------------------------------------------- rows of the per-agent outputs
# AgentOutputs.real (8, n): float per agent
REAL_SLOT_ERROR = 0  # m, inf if not sensed
REAL_CLEARANCE = 1  # m, to the nearest obstacle or quadrotor surface
REAL_REWARD = 2  # the sum of the terms
REAL_TERMS = 3  # the first of the reward terms, in rewards.TERMS order
REAL_ROWS = 8
# AgentOutputs.events (5, n): bool per agent
EVENT_TERMINATED = 0
EVENT_OBSTACLE = 1
EVENT_AGENT = 2
EVENT_CRASH = 3
EVENT_OUT_OF_BOUNDS = 4
EVENT_ROWS = 5
# EnvOutputs.flags (2, B): bool per environment
ENV_TRUNCATED = 0
ENV_DONE = 1
ENV_ROWS = 2
# Episode.acc (5, B): the episode accumulators per environment
ACC_SQUARED_ERROR = 0  # sum of the squared slot errors of the agents still flying
ACC_COUNT = 1  # how many agent-steps that sum holds
ACC_PAIRS = 2  # touching pairs of quadrotors
ACC_RETURN = 3  # sum over steps of the mean reward of the formation
ACC_MIN_CLEARANCE = 4  # least obstacle clearance (m)
ACC_ROWS = 5

# ------------------------------------------------------------------ records
Vehicle = namedtuple("Vehicle", "params gains limits")
"""The airframe and its controller: ``params`` QuadParams.as_array (5,), ``gains`` Gains.as_array
(12,), ``limits`` Limits.as_array (5,)."""

Rotors = namedtuple("Rotors", "params speeds wind physics held")
"""A rotor-level airframe's part of the step: ``params`` RotorParams.as_array (ROTOR_ROWS,), what
the controller (the PD cascade's rotor-speed loop, the inverse mixer) assumes; ``physics`` (n,
PHYS_ROWS) each agent's physical parameters (rows PHYS_*), what the integrator flies;
``speeds`` (n, 4) the rotor speeds (rad/s), advanced in place beside the state; ``wind`` (Bw, Sw, 3)
the wind velocity (m/s, earth frame) per environment and physics substep of the call, ``Bw`` 1 (the
same for all) or the number of environments, ``Sw`` 1 (held over the call) or the substeps."""

Command = namedtuple("Command", "mode scale offset")
"""How actions become commands: ``mode`` one of the modes above; ``scale``, ``offset`` (4,)."""

World = namedtuple("World", "agents_per_env obstacles obstacle_mask quad_radius")
"""Agent ``i`` lives in env ``i // agents_per_env``, whose cylinders are ``obstacles[env]`` (M, 3:
x, y, radius) where ``obstacle_mask[env]``; ``quad_radius`` (m)."""

Sensor = namedtuple("Sensor", "num_neighbors num_obstacles sensing_radius altitude low high")
"""The observation: ``num_neighbors`` and ``num_obstacles`` slots, the ``sensing_radius`` (m), the
slots' ``altitude`` (m), and the observation space's ``low`` and ``high`` (D,)."""

Formation = namedtuple("Formation", "leader offsets")
"""Where the slots are: ``leader`` (B, 4) the virtual leaders' ``x, y, vx, vy``; ``offsets`` (n, 2) the
offset of each agent's own slot (agent ``i`` of env ``e`` is row ``e N + i``: the formation's offsets,
repeated per env, in the order of the env's slot assignment)."""

Rules = namedtuple("Rules", "bounds weights dt tolerance max_steps goal_step")
"""How a step is judged: ``bounds`` (3, 2) m; ``weights`` rewards.weights_array (7,); the agent
step ``dt`` (s); the success ``tolerance`` (m); ``max_steps``; ``goal_step``, the first step at
which the leader has arrived."""

Episode = namedtuple("Episode", "alive flags last_error acc steps goal_time")
"""The episode's bookkeeping, updated in place: per agent, ``alive`` (n,) bool, ``flags`` (n,)
the OR of its end flags, ``last_error`` (n,) its last slot error (NaN once out); per environment,
``acc`` (ACC_ROWS, B), ``steps`` (B,) the agent steps taken, ``goal_time`` (B,) s, inf until
the formation holds its slots at the destination."""

AgentOutputs = namedtuple("AgentOutputs", "obs real events")
"""Per agent: ``obs`` (n, D) float32, ``real`` (REAL_ROWS, n), ``events`` (EVENT_ROWS, n)."""

Nearest = namedtuple(
    "Nearest",
    "neighbor_distance neighbor_index obstacle_distance obstacle_index cell_start cell_items cell_points"
    " pair_closest2 pair_touching",
)
"""Scratch for the neighbour search: rows (n, max(k, 1)) for the k-nearest insertion of the
neighbours and obstacles; the cell list of each environment's agents, ``cell_start`` (B, C + 1)
(the agents of cell ``c`` of env ``e`` are ``cell_items[e N + cell_start[e, c] : e N +
cell_start[e, c + 1]]``, C cells at most), ``cell_items`` (n,) and ``cell_points`` (n, 3), the
items' positions in the same order (so that a cell's scan reads memory in sequence), or all three
empty ((0, 1), (0,) and (0, 3)): every pair is compared (see
:func:`formation_env.kernels.sense.build_cells`); with a cell list, ``pair_closest2`` (n,) and
``pair_touching`` (n,) for :func:`formation_env.kernels.sense.pair_scan` (else empty)."""

# From this many agents per environment, the neighbour search uses a cell list (the same
# neighbours, order and bits as comparing every pair, docs/swarms.md); below, every pair.
CELL_LIST_MIN_AGENTS = 64
CELLS_PER_AGENT = 4  # the most cells of a list, per agent of the environment


def nearest_scratch(
    n: int, num_neighbors: int, num_obstacles: int, agents_per_env: int | None = None, cells: bool | None = None
) -> Nearest:
    """A :class:`Nearest` for ``n`` agents, ``agents_per_env`` to an environment (default: one
    environment); ``cells``: a cell list for the neighbour search (None: from
    CELL_LIST_MIN_AGENTS agents per environment)."""
    kn, ko = max(int(num_neighbors), 1), max(int(num_obstacles), 1)
    per_env = n if agents_per_env is None else int(agents_per_env)
    if cells is None:
        cells = per_env >= CELL_LIST_MIN_AGENTS
    envs = n // max(per_env, 1) if cells else 0
    return Nearest(
        np.empty((n, kn)),
        np.empty((n, kn), dtype=np.int64),
        np.empty((n, ko)),
        np.empty((n, ko), dtype=np.int64),
        np.zeros((envs, max(CELLS_PER_AGENT * per_env, 16) + 1 if cells else 1), dtype=np.int64),
        np.zeros(n if cells else 0, dtype=np.int64),
        np.zeros((n if cells else 0, 3)),
        np.zeros(n if cells else 0),
        np.zeros(n if cells else 0, dtype=np.int64),
    )


def physics_rows(quad: np.ndarray, rotor: np.ndarray, n: int, factors: np.ndarray | None = None) -> np.ndarray:
    """Rotors.physics (n, PHYS_ROWS) for ``n`` agents of the airframe ``quad`` (QuadParams.as_array)
    and ``rotor`` (RotorParams.as_array): the nominal values, or with ``factors`` (5, n) (the rows
    of formation_env.randomisation.VEHICLE_FACTORS: mass, inertia, motor_tau, thrust, drag) each
    agent's nominal value times its factor."""
    out = np.empty((n, PHYS_ROWS))
    out[:, PHYS_MASS] = quad[0]
    out[:, PHYS_IXX : PHYS_IZZ + 1] = quad[1:4]
    out[:, PHYS_THRUST_LIN] = rotor[ROTOR_THRUST_LIN]
    out[:, PHYS_THRUST_QUAD] = rotor[ROTOR_THRUST_QUAD]
    out[:, PHYS_TORQUE_RATIO] = rotor[ROTOR_TORQUE_RATIO]
    out[:, PHYS_TAU] = rotor[ROTOR_TAU]
    out[:, PHYS_DRAG_XY] = rotor[ROTOR_DRAG_XY]
    out[:, PHYS_DRAG_Z] = rotor[ROTOR_DRAG_Z]
    if factors is not None:
        mass, inertia, tau, thrust, drag = factors
        out[:, PHYS_MASS] *= mass
        out[:, PHYS_IXX : PHYS_IZZ + 1] *= inertia[:, None]
        out[:, PHYS_TAU] *= tau
        out[:, PHYS_THRUST_LIN] *= thrust
        out[:, PHYS_THRUST_QUAD] *= thrust
        out[:, PHYS_DRAG_XY] *= drag
        out[:, PHYS_DRAG_Z] *= drag
    return out
