"""Cross-check of the rigid-body dynamics against Pinocchio.

Each preset is stripped of everything hydrodynamic (added mass, damping, drag, skin
friction, buoyancy, payload): what is left is a plain rigid multibody under gravity, which
Pinocchio computes independently (its own CRBA / RNEA / ABA, quaternion free-flyer, its own
joint models). The same mechanism is built in Pinocchio from the very same TOML numbers,
and our mass matrix, bias forces, inverse and forward dynamics, body frames, tip Jacobian
and energies are compared at random states, to ~1e-9 relative.

Besides the two presets as shipped (where every joint axis is the y axis, every joint
origin unrotated and every centre of mass on the link axis), each comparison also runs on
a "generic" variant: the same preset with random joint origins and orientations (rpy),
random joint axes, off-axis centres of mass, full (non-diagonal) inertia tensors, a
vehicle centre of gravity off the centre line, an explicit end-effector frame and a point
payload at it. That variant exercises the rpy convention, the axis handling, the parallel
axis terms and the payload lumping, which the presets alone leave untested.

Conventions (ours): twists/wrenches linear-first [v; w]; vehicle frame at the centre of
buoyancy, x forward, y starboard, z down; earth NED with gravity along +z; zeta =
[nu_free (body frame), qdot]; eta = [x, y, z, roll, pitch, yaw] with R = Rz Ry Rx.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from uvms_gym import Model

try:
    import tomllib  # Python >= 3.11
except ModuleNotFoundError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

pin = pytest.importorskip("pinocchio")

RTOL = 1e-9  # relative tolerance per entry
ATOL_REL = 1e-12  # absolute floor, relative to the largest entry (for structural zeros)
NSTATES = 25

PRESET_6DOF = "paper-6dof"
PRESET_PLANAR = "paper-planar"


# ---------------------------------------------------------------------------------------
# TOML handling: strip the hydrodynamics, write the description back.
# ---------------------------------------------------------------------------------------


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"non-finite float {v!r}")
        return repr(v)  # shortest round-trip representation: the value is kept exactly
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, np.floating):
        return _toml_value(float(v))
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(doc: dict) -> str:
    """Serialise a model description (top-level keys, tables, arrays of tables)."""
    out = []
    for k, v in doc.items():
        if not isinstance(v, dict | list) or (isinstance(v, list) and not _is_tables(v)):
            out.append(f"{k} = {_toml_value(v)}")
    for k, v in doc.items():
        if isinstance(v, dict):
            out.append(f"\n[{k}]")
            out.extend(_table_body(v))
        elif isinstance(v, list) and _is_tables(v):
            for t in v:
                out.append(f"\n[[{k}]]")
                out.extend(_table_body(t))
    return "\n".join(out) + "\n"


def _is_tables(v: list) -> bool:
    return len(v) > 0 and all(isinstance(x, dict) for x in v)


def _table_body(t: dict) -> list[str]:
    lines = []
    for k, v in t.items():
        if isinstance(v, dict) or (isinstance(v, list) and _is_tables(v)):
            raise ValueError(f"nested table {k!r} not supported")
        lines.append(f"{k} = {_toml_value(v)}")
    return lines


def rigid_spec(name: str) -> dict:
    """The preset's description with every hydrodynamic effect removed."""
    spec = tomllib.loads(Model.preset(name).to_toml())
    v = spec["vehicle"]
    v["added_mass"] = [[0.0] * 6 for _ in range(6)]
    v["linear_damping"] = [0.0] * 6
    v["quadratic_damping"] = [0.0] * 6
    v["displaced_volume"] = 0.0
    for link in spec["links"]:
        link["added_mass_coefficient"] = 0.0
        link["axial_added_mass_coefficient"] = 0.0
        link["drag_coefficient"] = 0.0
        link["skin_friction_coefficient"] = 0.0
        link["displaced_volume"] = 0.0
    spec["payload"] = {"mass": 0.0, "displaced_volume": 0.0}
    spec["environment"]["current"] = [0.0, 0.0, 0.0]
    return spec


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return rot_zyx(*rng.uniform(-math.pi, math.pi, 3))


def _random_inertia(rng: np.random.Generator, lo: float, hi: float) -> list[list[float]]:
    """A physical rotational inertia: principal moments in [lo, hi] with hi < 2 lo (so the
    triangle inequality holds), random principal axes, exactly symmetric."""
    r = _random_rotation(rng)
    i = r @ np.diag(rng.uniform(lo, hi, 3)) @ r.T
    i = 0.5 * (i + i.T)
    return i.tolist()


def generic_spec(name: str, seed: int) -> dict:
    """The rigid preset with a generic (non-planar, non-aligned) arm and a payload."""
    rng = np.random.default_rng(seed)
    spec = rigid_spec(name)
    v = spec["vehicle"]
    v["center_of_gravity"] = rng.uniform(-0.08, 0.08, 3).tolist()
    v["inertia"] = _random_inertia(rng, 15.0, 28.0)
    for link in spec["links"]:
        link["joint_origin_xyz"] = rng.uniform(-0.4, 0.4, 3).tolist()
        link["joint_origin_rpy"] = rng.uniform(-math.pi, math.pi, 3).tolist()
        axis = rng.normal(size=3)
        link["joint_axis"] = (axis / np.linalg.norm(axis)).tolist()
        link["mass"] = float(rng.uniform(3.0, 12.0))
        link["center_of_mass"] = rng.uniform(-0.2, 0.3, 3).tolist()
        link["inertia"] = _random_inertia(rng, 0.05, 0.09)
    spec["end_effector"] = {
        "origin_xyz": rng.uniform(-0.2, 0.4, 3).tolist(),
        "origin_rpy": rng.uniform(-math.pi, math.pi, 3).tolist(),
    }
    spec["payload"] = {"mass": 4.0, "displaced_volume": 0.0}
    return spec


def load(spec: dict) -> Model:
    text = to_toml(spec)
    assert tomllib.loads(text) == spec, "TOML writer does not round-trip"
    return Model.from_toml_str(text, "test_pinocchio")


# ---------------------------------------------------------------------------------------
# Pinocchio model of the same mechanism.
# ---------------------------------------------------------------------------------------


def rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (body -> earth; child -> parent)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def tip_pose(spec: dict) -> pin.SE3:
    """End-effector frame in the last link frame (default: the tip of its cylinder)."""
    ee = spec.get("end_effector")
    if ee is not None:
        return pin.SE3(rot_zyx(*ee.get("origin_rpy", [0.0] * 3)), np.array(ee["origin_xyz"]))
    last = spec["links"][-1]
    return pin.SE3(np.eye(3), np.array(last["direction"]) * last["length"])


def build_pinocchio(spec: dict, base: str) -> tuple[pin.Model, int]:
    """The rigid multibody of `spec` in Pinocchio; returns (model, tip frame id).

    base "free": one free-flyer joint (velocity [v_local; w_local], the same as our nu).
    base "planar": prismatic x, prismatic z, revolute y (massless intermediate bodies),
    coordinates (x, z, theta) with earth-frame rates (see `PlanarMap`).
    """
    model = pin.Model()
    g = spec["environment"]["gravity"]
    model.gravity = pin.Motion(np.array([0.0, 0.0, g]), np.zeros(3))
    identity = pin.SE3.Identity()
    if base == "free":
        parent = model.addJoint(0, pin.JointModelFreeFlyer(), identity, "vehicle")
    elif base == "planar":
        jx = model.addJoint(0, pin.JointModelPX(), identity, "surge")
        jz = model.addJoint(jx, pin.JointModelPZ(), identity, "heave")
        parent = model.addJoint(jz, pin.JointModelRY(), identity, "pitch")
    else:
        raise ValueError(base)
    v = spec["vehicle"]
    model.appendBodyToJoint(
        parent,
        pin.Inertia(v["mass"], np.array(v["center_of_gravity"]), np.array(v["inertia"])),
        identity,
    )
    for link in spec["links"]:
        placement = pin.SE3(
            rot_zyx(*link.get("joint_origin_rpy", [0.0] * 3)),
            np.array(link["joint_origin_xyz"]),
        )
        axis = np.array(link["joint_axis"], dtype=float)
        joint = pin.JointModelRevoluteUnaligned(axis / np.linalg.norm(axis))
        parent = model.addJoint(parent, joint, placement, link["name"])
        model.appendBodyToJoint(
            parent,
            pin.Inertia(link["mass"], np.array(link["center_of_mass"]), np.array(link["inertia"])),
            identity,
        )
    tip = tip_pose(spec)
    payload = spec.get("payload", {}).get("mass", 0.0)
    if payload > 0.0:
        model.appendBodyToJoint(
            parent, pin.Inertia(payload, tip.translation, np.zeros((3, 3))), identity
        )
    fid = model.addFrame(pin.Frame("tip", parent, tip, pin.FrameType.OP_FRAME))
    return model, fid


class PlanarMap:
    r"""Velocity map between our planar coordinates and Pinocchio's.

    Our planar vehicle has free body-frame velocities (u, w, q) (surge, heave, pitch rate);
    Pinocchio's chain PX-PZ-RY has coordinates (x, z, theta) and velocities (xdot, zdot,
    thetadot) in the earth frame. With the attitude a pure pitch R = Ry(theta),

        [xdot; 0; zdot] = Ry(theta) [u; 0; w]  =>  xdot =  u cos(theta) + w sin(theta),
                                                    zdot = -u sin(theta) + w cos(theta),

    and thetadot = q (for a pure pitch the body rate about y is the Euler rate). Hence

        zeta_pin = T(theta) zeta,   T = blockdiag([[c, s], [-s, c]], 1, I_n),

    T orthogonal (T^-1 = T^T). Differentiating, zetadot_pin = T zetadot + Tdot zeta with
    Tdot = thetadot dT/dtheta, dT/dtheta = blockdiag([[-s, c], [-c, -s]], 0, 0_n), and
    thetadot = zeta[2].

    Generalised forces follow from the invariance of power, tau^T zeta = tau_pin^T zeta_pin
    = tau_pin^T T zeta for every zeta, so tau = T^T tau_pin (the body-frame surge and heave
    forces are the earth-frame x and z forces rotated by R^T, and the pitch moment is the
    same). Substituting into Pinocchio's M_pin zetadot_pin + nle_pin(zeta_pin) = tau_pin:

        tau = T^T M_pin T zetadot + T^T (M_pin Tdot zeta + nle_pin)

    so in our coordinates M = T^T M_pin T and h = T^T (nle_pin + M_pin Tdot zeta), and
    inverse dynamics is tau = T^T rnea_pin(q, T zeta, T zetadot + Tdot zeta). Forward
    dynamics: zetadot = T^-1 (aba_pin(q, T zeta, T^-T tau) - Tdot zeta). A tip Jacobian
    (earth-frame tip velocity = J_pin zeta_pin) becomes J = J_pin T.
    """

    def __init__(self, theta: float, zeta: np.ndarray):
        n = len(zeta)
        c, s = math.cos(theta), math.sin(theta)
        self.t = np.eye(n)
        self.t[:2, :2] = [[c, s], [-s, c]]
        self.tdot = np.zeros((n, n))
        self.tdot[:2, :2] = np.array([[-s, c], [-c, -s]]) * zeta[2]


# ---------------------------------------------------------------------------------------
# Random states and comparisons.
# ---------------------------------------------------------------------------------------


def assert_close(ours: np.ndarray, ref: np.ndarray, what: str, errors: dict) -> None:
    """|ours - ref| <= RTOL |ref| + ATOL_REL max|ref|, entry by entry."""
    ours, ref = np.asarray(ours, float), np.asarray(ref, float)
    assert ours.shape == ref.shape, f"{what}: shape {ours.shape} vs {ref.shape}"
    scale = float(np.max(np.abs(ref)))
    diff = np.abs(ours - ref)
    bound = RTOL * np.abs(ref) + ATOL_REL * scale
    errors[what] = max(errors.get(what, 0.0), float(np.max(diff / (np.abs(ref) + scale * 1e-3))))
    if np.any(diff > bound):
        k = tuple(int(i) for i in np.unravel_index(np.argmax(diff - bound), diff.shape))
        raise AssertionError(
            f"{what}: entry {k}: ours {ours[k]!r} vs Pinocchio {ref[k]!r} "
            f"(|diff| {diff[k]:.3e} > {bound[k]:.3e})\nours =\n{ours}\npinocchio =\n{ref}"
        )


def random_state(rng: np.random.Generator, model: Model, planar: bool):
    nj, nd = model.njoints, model.ndof
    if planar:
        eta = np.array([*rng.uniform(-5.0, 5.0, 2), rng.uniform(-math.pi, math.pi)])
    else:
        eta = np.concatenate([rng.uniform(-5.0, 5.0, 3), rng.uniform(-math.pi, math.pi, 3)])
    q = rng.uniform(-1.4, 1.4, nj)
    zeta = rng.uniform(-1.5, 1.5, nd)
    zeta_dot = rng.uniform(-3.0, 3.0, nd)
    tau = rng.uniform(-200.0, 200.0, nd)
    return eta, q, zeta, zeta_dot, tau


def pin_config_6dof(eta: np.ndarray, q: np.ndarray) -> np.ndarray:
    quat = pin.Quaternion(rot_zyx(*eta[3:])).coeffs()  # [qx, qy, qz, qw]
    return np.concatenate([eta[:3], quat, q])


def symmetric_crba(pmodel, pdata, qp) -> np.ndarray:
    m = np.array(pin.crba(pmodel, pdata, qp))
    return np.triu(m) + np.triu(m, 1).T


CASES = [
    pytest.param(PRESET_6DOF, None, id="6dof-preset"),
    pytest.param(PRESET_6DOF, 7, id="6dof-generic"),
]
PLANAR_CASES = [
    pytest.param(PRESET_PLANAR, None, id="planar-preset"),
    pytest.param(PRESET_PLANAR, 11, id="planar-generic"),
]


def _spec(name: str, seed: int | None) -> dict:
    return rigid_spec(name) if seed is None else generic_spec(name, seed)


def test_rigid_spec_is_rigid_and_round_trips():
    """The stripped description loads, round-trips, and has no hydrostatics left."""
    for name in (PRESET_6DOF, PRESET_PLANAR):
        spec = rigid_spec(name)
        m = load(spec)
        back = tomllib.loads(m.to_toml())
        assert back["vehicle"] == spec["vehicle"]
        assert back["links"] == spec["links"]
        assert back["payload"] == spec["payload"]
        mass, volume = m.totals
        assert volume == 0.0
        assert mass == spec["vehicle"]["mass"] + sum(link["mass"] for link in spec["links"])


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_6dof_against_pinocchio(name, seed):
    spec = _spec(name, seed)
    ours = load(spec)
    assert ours.free_dofs == ["surge", "sway", "heave", "roll", "pitch", "yaw"]
    pmodel, _ = build_pinocchio(spec, "free")
    pdata = pmodel.createData()
    assert pmodel.nv == ours.ndof
    rng = np.random.default_rng(1000 + (seed or 0))
    errors: dict = {}
    for _ in range(NSTATES):
        eta, q, zeta, zeta_dot, tau = random_state(rng, ours, planar=False)
        qp = pin_config_6dof(eta, q)
        m_pin = symmetric_crba(pmodel, pdata, qp)
        assert_close(ours.mass_matrix(eta, q), m_pin, "mass matrix", errors)
        nle = np.array(pin.nonLinearEffects(pmodel, pdata, qp, zeta))
        assert_close(ours.bias_forces(eta, q, zeta), nle, "bias forces", errors)
        tau_pin = np.array(pin.rnea(pmodel, pdata, qp, zeta, zeta_dot))
        assert_close(ours.inverse_dynamics(eta, q, zeta, zeta_dot), tau_pin, "rnea", errors)
        acc = np.array(pin.aba(pmodel, pdata, qp, zeta, tau))
        assert_close(ours.forward_dynamics(eta, q, zeta, tau), acc, "aba", errors)
        g_pin = np.array(pin.computeGeneralizedGravity(pmodel, pdata, qp))
        assert_close(ours.restoring_forces(eta, q), g_pin, "gravity", errors)
    print(name, seed, {k: f"{v:.1e}" for k, v in errors.items()})


@pytest.mark.parametrize(("name", "seed"), PLANAR_CASES)
def test_planar_against_pinocchio(name, seed):
    spec = _spec(name, seed)
    ours = load(spec)
    assert ours.free_dofs == ["surge", "heave", "pitch"]
    pmodel, _ = build_pinocchio(spec, "planar")
    pdata = pmodel.createData()
    assert pmodel.nv == ours.ndof
    rng = np.random.default_rng(2000 + (seed or 0))
    errors: dict = {}
    for _ in range(NSTATES):
        eta, q, zeta, zeta_dot, tau = random_state(rng, ours, planar=True)
        qp = np.concatenate([eta, q])  # (x, z, theta, q)
        tm = PlanarMap(eta[2], zeta)
        t, tdot = tm.t, tm.tdot
        zeta_pin = t @ zeta
        m_pin = symmetric_crba(pmodel, pdata, qp)
        assert_close(ours.mass_matrix(eta, q), t.T @ m_pin @ t, "mass matrix", errors)
        nle = np.array(pin.nonLinearEffects(pmodel, pdata, qp, zeta_pin))
        h = t.T @ (nle + m_pin @ tdot @ zeta)
        assert_close(ours.bias_forces(eta, q, zeta), h, "bias forces", errors)
        # The full 6-vector form of eta is the same configuration.
        eta6 = np.array([eta[0], 0.0, eta[1], 0.0, eta[2], 0.0])
        assert_close(ours.mass_matrix(eta6, q), t.T @ m_pin @ t, "mass matrix (eta6)", errors)
        assert_close(ours.bias_forces(eta6, q, zeta), h, "bias forces (eta6)", errors)
        a_pin = t @ zeta_dot + tdot @ zeta
        tau_pin = np.array(pin.rnea(pmodel, pdata, qp, zeta_pin, a_pin))
        inv = ours.inverse_dynamics(eta, q, zeta, zeta_dot)
        assert_close(inv, t.T @ tau_pin, "rnea", errors)
        acc_pin = np.array(pin.aba(pmodel, pdata, qp, zeta_pin, np.linalg.solve(t.T, tau)))
        acc = np.linalg.solve(t, acc_pin - tdot @ zeta)
        assert_close(ours.forward_dynamics(eta, q, zeta, tau), acc, "aba", errors)
        g_pin = np.array(pin.computeGeneralizedGravity(pmodel, pdata, qp))
        assert_close(ours.restoring_forces(eta, q), t.T @ g_pin, "gravity", errors)
    print(name, seed, {k: f"{v:.1e}" for k, v in errors.items()})


@pytest.mark.parametrize(("name", "seed"), CASES + PLANAR_CASES)
def test_kinematics_and_energy_against_pinocchio(name, seed):
    """Body frames, end-effector pose, tip Jacobian, kinetic and potential energy."""
    spec = _spec(name, seed)
    ours = load(spec)
    planar = len(ours.free_dofs) == 3
    pmodel, fid = build_pinocchio(spec, "planar" if planar else "free")
    pdata = pmodel.createData()
    body_joints = [pmodel.njoints - 1 - ours.njoints + k for k in range(ours.njoints + 1)]
    rng = np.random.default_rng(3000 + (seed or 0))
    errors: dict = {}
    for _ in range(NSTATES):
        eta, q, zeta, _, _ = random_state(rng, ours, planar=planar)
        if planar:
            qp = np.concatenate([eta, q])
            t = PlanarMap(eta[2], zeta).t
        else:
            qp = pin_config_6dof(eta, q)
            t = np.eye(ours.ndof)
        zeta_pin = t @ zeta
        pin.forwardKinematics(pmodel, pdata, qp, zeta_pin)
        pin.updateFramePlacements(pmodel, pdata)
        frames = ours.frames(eta, q)
        assert frames.shape == (ours.njoints + 2, 4, 4)
        for b, jid in enumerate(body_joints):
            assert_close(frames[b], pdata.oMi[jid].homogeneous, f"frame {b}", errors)
        tip = pdata.oMf[fid]
        pos, rot = ours.end_effector(eta, q)
        assert_close(frames[-1], tip.homogeneous, "tip frame", errors)
        assert_close(pos, tip.translation, "tip position", errors)
        assert_close(rot, tip.rotation, "tip rotation", errors)
        j_pin = pin.computeFrameJacobian(
            pmodel, pdata, qp, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        assert_close(ours.jacobian(eta, q), np.array(j_pin) @ t, "jacobian", errors)
        kinetic, potential = ours.energy(eta, q, zeta)
        ke = pin.computeKineticEnergy(pmodel, pdata, qp, zeta_pin)
        pe = pin.computePotentialEnergy(pmodel, pdata, qp)
        assert_close(np.array([kinetic]), np.array([ke]), "kinetic energy", errors)
        assert_close(np.array([potential]), np.array([pe]), "potential energy", errors)
    print(name, seed, {k: f"{v:.1e}" for k, v in errors.items()})


def test_comparison_detects_small_and_hydrodynamic_differences():
    """Negative controls: the checks above are able to fail."""
    spec = rigid_spec(PRESET_6DOF)
    pmodel, _ = build_pinocchio(spec, "free")
    pdata = pmodel.createData()
    rng = np.random.default_rng(4)
    eta, q, zeta, _, _ = random_state(rng, load(spec), planar=False)
    qp = pin_config_6dof(eta, q)
    m_pin = symmetric_crba(pmodel, pdata, qp)
    nle = np.array(pin.nonLinearEffects(pmodel, pdata, qp, zeta))
    # A 1e-7 relative change of one link's mass is caught.
    spec["links"][2]["mass"] *= 1.0 + 1e-7
    perturbed = load(spec)
    with pytest.raises(AssertionError):
        assert_close(perturbed.mass_matrix(eta, q), m_pin, "mass matrix", {})
    with pytest.raises(AssertionError):
        assert_close(perturbed.bias_forces(eta, q, zeta), nle, "bias forces", {})
    # The shipped (hydrodynamic) preset is not the rigid multibody.
    full = Model.preset(PRESET_6DOF)
    with pytest.raises(AssertionError):
        assert_close(full.mass_matrix(eta, q), m_pin, "mass matrix", {})
    with pytest.raises(AssertionError):
        assert_close(full.bias_forces(eta, q, zeta), nle, "bias forces", {})
