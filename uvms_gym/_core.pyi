"""Type stubs of the native module ``uvms_gym._core`` (Rust, PyO3).

Conventions: SI units and radians. Earth frame NED (z down). Body frame at the vehicle's
centre of buoyancy (x forward, y starboard, z down). ``eta`` is the vehicle pose
[x, y, z, phi, theta, psi] in the earth frame (ZYX Euler angles); any method that takes
``eta`` also accepts the free subset (for ``paper-planar``: [x, z, theta]). ``q`` are the
joint angles (n,). ``zeta`` = [nu_free (body-frame velocities of the free vehicle DOFs,
in the order surge sway heave roll pitch yaw), qdot] (ndof,). ``tau`` = [tau_v free
(body-frame wrench), tau_m (joint torques)] (ndof,), N and N m. All arrays are float64.
Bad shapes or non-finite values raise ValueError naming the argument; non-numeric input
raises TypeError.
"""

import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

PRESETS: list[str]

# ---- Model (physics core) ----------------------------------------------------------------

class Model:
    """An immutable UVMS model with its own scratch buffers (not thread-safe)."""

    @staticmethod
    def preset(name: str) -> Model:
        """A shipped preset ("paper-planar", "paper-6dof"); ValueError lists the names."""
    @staticmethod
    def from_toml(path: str | os.PathLike[str]) -> Model:
        """Read a TOML model file (format: docs/model-format.md). Errors name file and key."""
    @staticmethod
    def from_toml_str(text: str, source: str = "<string>") -> Model: ...
    @staticmethod
    def from_urdf(
        path: str | os.PathLike[str],
        *,
        vehicle: str | Model | None = None,
        mount_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0),
        mount_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
        tip_link: str | None = None,
        free_dofs: list[str] | None = None,
        hydrodynamics: str = "auto",
    ) -> Model:
        """An arm from a URDF file (docs/model-format.md, "URDF"). ``vehicle`` None: the
        URDF's root link is the vehicle (all six DOFs free unless ``free_dofs``; ``[]`` is
        a fixed base); else a preset name, TOML path or Model (its own arm replaced), on which the
        root is mounted at ``mount_xyz`` (m) / ``mount_rpy`` (rad, R = Rz Ry Rx) in its body
        frame. The arm is the chain from the root to ``tip_link`` (default: the only leaf).
        ``hydrodynamics``: "none" (dry: the URDF's rigid body exactly), "auto" (a cylinder
        per link, default coefficients) or a TOML file of per-link values. Warns (UserWarning)
        for each branch merged off the chain; ValueError names the link or joint otherwise."""
    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        """Pickling: the model travels as its exact description (to_toml)."""
    def to_toml(self) -> str:
        """The model's TOML description (round-trips through from_toml_str)."""
    def with_payload(self, mass: float, volume: float = 0.0) -> Model:
        """A copy with a point payload (kg, m^3) at the end-effector origin."""
    @property
    def name(self) -> str: ...
    @property
    def ndof(self) -> int:
        """Length of zeta: free vehicle DOFs + joints."""
    @property
    def njoints(self) -> int: ...
    @property
    def nthrusters(self) -> int: ...
    @property
    def free_dofs(self) -> list[str]:
        """Names of the free vehicle DOFs, e.g. ["surge", "heave", "pitch"]."""
    @property
    def free_indices(self) -> list[int]:
        """Indices (0..6) of the free DOFs in nu / eta / the rows of jacobian()."""
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def thruster_names(self) -> list[str]: ...
    @property
    def joint_limits(self) -> F64:
        """(n, 2) [lower, upper], rad."""
    @property
    def max_torques(self) -> F64:
        """(n,) joint torque bounds, N m."""
    @property
    def thrust_limits(self) -> F64:
        """(k, 2) [min (reverse, <= 0), max], N."""
    @property
    def thruster_positions(self) -> F64:
        """(k, 3) body-frame positions, m."""
    @property
    def thruster_directions(self) -> F64:
        """(k, 3) body-frame unit directions of positive thrust."""
    @property
    def thrust_matrix(self) -> F64:
        """(6, k) T: body-frame wrench [force; moment] at the CB per unit thrust."""
    @property
    def totals(self) -> tuple[float, float]:
        """(dry mass kg, displaced volume m^3) of the whole system incl. payload."""
    @property
    def hull_size(self) -> tuple[float, float, float] | None:
        """Hull box [length, width, height], m (drawing only)."""
    @property
    def water_density(self) -> float: ...
    @property
    def gravity(self) -> float: ...
    def mass_matrix(self, eta: ArrayLike, q: ArrayLike) -> F64:
        """(ndof, ndof) M(q): rigid + added mass, symmetric positive definite."""
    def bias_forces(self, eta: ArrayLike, q: ArrayLike, zeta: ArrayLike) -> F64:
        """(ndof,) h = C zeta + D zeta + G, so that M zeta_dot + h = tau."""
    def restoring_forces(self, eta: ArrayLike, q: ArrayLike) -> F64:
        """(ndof,) G: gravity at each CG, buoyancy at each CB (paper Eq. 7 sign)."""
    def forward_dynamics(
        self, eta: ArrayLike, q: ArrayLike, zeta: ArrayLike, tau: ArrayLike
    ) -> F64:
        """(ndof,) zeta_dot = M^-1 (tau - h)."""
    def inverse_dynamics(
        self, eta: ArrayLike, q: ArrayLike, zeta: ArrayLike, zeta_dot: ArrayLike
    ) -> F64:
        """(ndof,) tau = M zeta_dot + h."""
    def end_effector(self, eta: ArrayLike, q: ArrayLike) -> tuple[F64, F64]:
        """(position (3,), rotation (3, 3) tool -> earth) of the tool frame, earth frame."""
    def jacobian(self, eta: ArrayLike, q: ArrayLike) -> F64:
        """(6, ndof) J with [p_dot_tip; omega_tip] (earth frame) = J zeta."""
    def centers(self, eta: ArrayLike, q: ArrayLike) -> tuple[F64, F64]:
        """(r_CG (3,), r_CB (3,)) of the whole system, earth frame, m."""
    def frames(self, eta: ArrayLike, q: ArrayLike) -> F64:
        """(njoints + 2, 4, 4) earth-frame poses: vehicle, each link, then the tool."""
    def energy(self, eta: ArrayLike, q: ArrayLike, zeta: ArrayLike) -> tuple[float, float]:
        """(kinetic 1/2 zeta^T M zeta incl. added mass, gravity + buoyancy potential), J."""
    def allocate(self, tau_v: ArrayLike, saturate: bool = True) -> F64:
        """(k,) thrusts F = T^+ tau_v for a free-DOF body wrench (paper Eq. 35); with
        saturate, all scaled by one factor into the limits (direction kept)."""
    def thrust_wrench(self, thrust: ArrayLike) -> F64:
        """(nfree,) tau_v = T F on the free vehicle DOFs."""
    def thruster_power(self, thrust: ArrayLike) -> float:
        """Ideal actuator-disk power sum |F|^1.5 / sqrt(2 rho A), W."""
    def step(
        self,
        eta: ArrayLike,
        q: ArrayLike,
        zeta: ArrayLike,
        tau: ArrayLike,
        dt: float,
        substeps: int = 1,
        integrator: str = "rk4",
    ) -> tuple[F64, F64, F64]:
        """Advance by dt s under constant tau in `substeps` steps ("rk4",
        "dp5" (Dormand-Prince 5th order, 6 evaluations) or "semi_implicit_euler");
        returns (eta, q, zeta), eta in the form given."""

# ---- The paper's algorithms (issue 3: trajectories, redundancy resolution, SMC) ----------
# Implemented in uvms-core `trajectory`, `redundancy`, `smc`, `energy`, `paper`; every
# quantity in SI units and radians, earth frame NED unless a body frame is stated.

PAPER_SETUP_KEYS: list[str]
PAPER_METHODS: list[str]

class TipTrajectory:
    """A tool-frame trajectory in the earth frame: hold, or a straight line with cubic
    (default) or quintic time scaling, position and orientation together (the turn is
    about one fixed earth-frame axis: R(t) = Exp(s(t) delta) R0)."""

    @staticmethod
    def hold(position: ArrayLike, rotation: ArrayLike) -> TipTrajectory:
        """Hold a pose: position (3,) m, rotation (3, 3) tool -> earth."""
    @staticmethod
    def line(
        start_position: ArrayLike,
        start_rotation: ArrayLike,
        end_position: ArrayLike,
        end_rotation: ArrayLike,
        duration: float,
        start_time: float = 0.0,
        scaling: str = "cubic",
    ) -> TipTrajectory:
        """From one pose to another over `duration` s from `start_time`; at rest before
        and after. scaling: "cubic" or "quintic"."""
    @staticmethod
    def line_by(
        start_position: ArrayLike,
        start_rotation: ArrayLike,
        delta_position: ArrayLike,
        delta_rotation: ArrayLike,
        duration: float,
        start_time: float = 0.0,
        scaling: str = "cubic",
    ) -> TipTrajectory:
        """Move by delta_position (3,) m and turn by the earth-frame rotation vector
        delta_rotation (3,) rad."""
    def sample(self, t: float) -> dict[str, F64]:
        """position (3,), rotation (3, 3), linear_velocity, angular_velocity,
        linear_acceleration, angular_acceleration (3,) at time t (earth frame)."""
    @property
    def end_time(self) -> float:
        """Time (s) after which the target is at rest."""

class PerformanceIndex:
    """J_p = J_p1 + J_p2 + J_p3 (paper Eq. 23), diagonal weights: J_p1 = 1/2 d^T W1 d with
    d = r_CG - r_CB (earth frame; w1 = [1, 1, 0] is the horizontal-only variant, the part
    that produces a restoring moment), J_p2 the joint-limit term (Eq. 21), J_p3 the
    roll/pitch term (Eq. 22)."""

    def __init__(
        self,
        model: Model,
        w1: ArrayLike | None = None,
        w2: ArrayLike | None = None,
        w3: ArrayLike | None = None,
    ) -> None:
        """w1 (3,) 1/m^2 (default [1, 1, 1]), w2 (n,) (default 0), w3 (2,) [roll, pitch]
        1/rad^2 (default 0); all >= 0."""
    def value(self, eta: ArrayLike, q: ArrayLike) -> tuple[float, float, float]:
        """(J_p1, J_p2, J_p3) at the configuration."""
    def gradient(self, eta: ArrayLike, q: ArrayLike) -> F64:
        """(ndof,) g with dJ_p/dt = g . zeta along the motion (zeta: body-frame
        quasi-velocities)."""
    @property
    def weights(self) -> dict[str, list[float]]: ...

def center_jacobians(model: Model, eta: ArrayLike, q: ArrayLike) -> tuple[F64, F64, F64, F64]:
    """(r_CG (3,), r_CB (3,), J_CG (3, ndof), J_CB (3, ndof)): whole-system centres of
    gravity and buoyancy (earth frame, m) with r_dot = J zeta."""

def euler_rate_matrix(roll: float, pitch: float) -> F64:
    """(3, 3) T with [phi_dot, theta_dot, psi_dot] = T omega_body (ZYX Euler rates)."""

class RedundancyResolver:
    """zeta_d = J+ (xdot_d + K_t e_t) + (I - J+ J)(gamma - kappa grad J_p) (paper Eqs.
    16-24), J+ the damped least-squares pseudo-inverse (exact while sigma_min(J) >=
    dls_threshold). Task rows: default the free vehicle DOFs' rows of [p; omega] (planar:
    [x, z, theta_y])."""

    def __init__(
        self,
        model: Model,
        kappa: float = 0.0,
        task_gain: float = 0.0,
        w1: ArrayLike | None = None,
        w2: ArrayLike | None = None,
        w3: ArrayLike | None = None,
        dls_threshold: float = 0.05,
        dls_max_damping: float = 0.05,
        task_rows: list[int] | None = None,
    ) -> None: ...
    def resolve(
        self,
        eta: ArrayLike,
        q: ArrayLike,
        trajectory: TipTrajectory,
        t: float,
        kappa_scale: float = 1.0,
        gamma: ArrayLike | None = None,
    ) -> F64:
        """(ndof,) zeta_d at the configuration for the target at time t."""
    @property
    def jacobian(self) -> F64:
        """(m, ndof) task Jacobian of the last resolve."""
    @property
    def pinv(self) -> F64:
        """(ndof, m) J+ of the last resolve."""
    @property
    def projector(self) -> F64:
        """(ndof, ndof) I - J+ J of the last resolve."""
    @property
    def gradient(self) -> F64:
        """(ndof,) grad J_p of the last resolve."""
    @property
    def task_rows(self) -> list[int]: ...
    @property
    def info(self) -> dict[str, float]:
        """j1, j2, j3, task_position_error (m), task_orientation_error (rad), sigma_min,
        damping (lambda^2) of the last resolve."""

class SlidingModeController:
    """tau = M^(zeta_r_dot) + (C^(q, zeta) + D^(zeta)) zeta_r + G^ + K1 s + K2 sat(s / Phi)
    (paper Eq. 25) on `model` as the nominal model, with e = [R_E^B (eta_d - eta) on the
    free DOFs (rotation vector for the attitude), q_d - q] (Eq. 26), s = zeta_d - zeta +
    Lambda e; K2 by Eq. 34 for the payload bound; thrusts by Eq. 35 with saturation, joint
    torques clipped. Gains default to SmcTuning::for_control_period(control_dt)."""

    def __init__(
        self,
        model: Model,
        control_dt: float = 1e-3,
        payload_mass_bound: float = 0.0,
        payload_volume_bound: float = 0.0,
        k2_rule: str = "eq34_componentwise",
        k2_margin: float = 0.1,
        lambda_: ArrayLike | None = None,
        k1_rate: ArrayLike | None = None,
        layer_rate: ArrayLike | None = None,
        k2: ArrayLike | None = None,
        phi_min: ArrayLike | None = None,
    ) -> None:
        """k2_rule: "constant", "eq34" (the paper's scalar bound) or "eq34_componentwise";
        lambda_, k1_rate, layer_rate (1/s), k2 (N or N m), phi_min: (ndof,) overrides."""
    def compute(
        self,
        eta: ArrayLike,
        q: ArrayLike,
        zeta: ArrayLike,
        eta_d: ArrayLike,
        q_d: ArrayLike,
        zeta_d: ArrayLike,
        zeta_dot_d: ArrayLike,
    ) -> dict[str, F64 | float | int]:
        """tau_command (ndof,) of Eq. 25, thrust (k,) after allocation and saturation,
        thrust_scale, tau_applied (ndof,) = [T F; clipped tau_m], joints_clipped, e, e_dot,
        s, zeta_r, zeta_r_dot, k2, phi (ndof,), eq34_bound."""
    @property
    def k1(self) -> F64:
        """(ndof, ndof) K1 of the last compute (symmetric positive definite)."""
    @property
    def config(self) -> dict[str, list[float] | float]: ...

class PaperController:
    """The paper's stack as a policy: redundancy resolution (method "ik", "han",
    "proposed" or "proposed_h") -> reference (eta_d, q_d, zeta_d, zeta_dot_d) -> SMC, all
    on `model` without its payload. Settings: the keys of `paper_setup()`."""

    def __init__(self, model: Model, method: str = "proposed", **settings: object) -> None: ...
    def reset(
        self, eta: ArrayLike, q: ArrayLike, trajectory: TipTrajectory, t0: float = 0.0
    ) -> None:
        """Start the reference at the configuration at time t0."""
    def act(self, eta: ArrayLike, q: ArrayLike, zeta: ArrayLike) -> dict[str, F64 | float | int]:
        """The SMC output (as SlidingModeController.compute) for the plant state at the
        reference's time; then the reference advances by control_dt."""
    @property
    def reference(self) -> dict[str, object]:
        """t, eta_d (6,), q_d, zeta_d, zeta_dot_d, j1, j2, j3, task_position_error."""
    @property
    def control_dt(self) -> float: ...

def paper_setup(preset: str = "paper-planar", **settings: object) -> dict[str, object]:
    """The reproduction's parameters (defaults documented in uvms-core `paper.rs`) with
    `settings` applied; unknown keys raise ValueError."""

def run_paper(
    simulation: int, method: str, preset: str = "paper-planar", **settings: object
) -> tuple[dict[str, F64], dict[str, object]]:
    """Run Simulation 1 (hold the tool) or 2 (the line with the unknown 10 kg object) with
    `method` natively (GIL released). Returns (trace: column -> (T,) array, every
    `record_every` control steps; summary: metrics over every control step)."""

# ---- Batch (UVMS-v0 environments) ---------------------------------------------------------

TASK_KEYS: list[str]
INFO_FIELDS: list[str]

class BatchState:
    """A saved batch state (``Batch.get_state``). It pickles as its bytes (a few kB per
    environment in the controller modes), which ``Batch.set_state`` of a batch made with
    the same model, size and task settings decodes, in any process."""

    def to_bytes(self) -> bytes:
        """The state encoded: every array, each environment's model variation, RNG
        stream, episode bookkeeping and controller (reference, caches), floats exact."""
    @staticmethod
    def from_bytes(data: bytes) -> BatchState:
        """A state from ``to_bytes``; checked when ``Batch.set_state`` decodes it."""

class Batch:
    """N native UVMS-v0 environments (docs/env.md). Use it through
    ``uvms_gym.vector_env.UVMSVectorEnv``; the buffers below are (N, ...) C-contiguous
    arrays that the step writes into (GIL released)."""

    def __init__(
        self,
        model: Model,
        num_envs: int,
        num_threads: int | None = None,
        autoreset: str = "next_step",
        **task: object,
    ) -> None:
        """``autoreset`` "next_step" or "same_step"; ``task``: any of TASK_KEYS."""
    def get_state(self) -> BatchState:
        """A copy of every environment's state (physics, model variation, controller
        reference and caches, RNG stream, episode bookkeeping)."""
    def set_state(self, state: BatchState) -> None:
        """Restore a ``get_state`` (live or from bytes) of a batch of the same model, size
        and task settings (ValueError naming ``state`` otherwise: another model, size,
        mode or setting, damaged bytes); stepping continues bit-identically."""
    @property
    def num_envs(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def num_threads(self) -> int: ...
    @property
    def control_dt(self) -> float: ...
    @property
    def max_steps(self) -> int: ...
    @property
    def action_mode(self) -> str: ...
    @property
    def power_scale(self) -> float:
        """P_s of the reward's energy term, W (``power_scale`` or the model's default)."""
    @property
    def obs_layout(self) -> list[tuple[str, int, int]]:
        """(block name, start index, length) of the observation."""
    @property
    def obs_bounds(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]: ...
    @property
    def info_fields(self) -> list[str]: ...
    @property
    def model(self) -> Model: ...
    def reset(
        self,
        obs: NDArray[np.float32],
        info: F64,
        seeds: list[int | None] | None = None,
        mask: NDArray[np.bool_] | None = None,
    ) -> None:
        """Reset all (or the masked) envs, reseeding env i with seeds[i] when given."""
    def step(
        self,
        actions: NDArray[np.float32],
        obs: NDArray[np.float32],
        reward: F64,
        terminated: NDArray[np.bool_],
        truncated: NDArray[np.bool_],
        info: F64,
        final_obs: NDArray[np.float32],
        final_info: F64,
        ended: NDArray[np.bool_],
    ) -> None:
        """One step of every env; ValueError (nothing changed) on bad shapes or NaN."""
    def bench_native(self, steps: int) -> float:
        """Seconds to step ``steps`` times with zero actions from Rust alone."""
    def controller_actions(self, out: NDArray[np.float32]) -> None:
        """The paper's controller as torque-mode actions (needs controller=True)."""
    def env_state(self, i: int) -> tuple[F64, F64, F64, float]:
        """(eta (6,), q (n,), zeta (ndof,), time s) of env i."""
    def episode(self, i: int) -> dict[str, object]:
        """Start pose, offsets, duration and payload of env i's episode."""
    def payload(self, i: int) -> float: ...
    def thrust(self, i: int) -> F64:
        """(k,) thrusts applied in env i's last step, N."""
    def frames(self, i: int) -> F64:
        """(nbodies + 1, 4, 4) earth-frame frames of env i (vehicle, links, tool)."""
    def tip_path(self, i: int) -> F64:
        """(3, 3): start, goal and current desired tip position of env i, m."""
