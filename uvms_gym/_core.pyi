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
        """Advance by dt s under constant tau in `substeps` steps ("rk4" or
        "semi_implicit_euler"); returns (eta, q, zeta), eta in the form given."""
