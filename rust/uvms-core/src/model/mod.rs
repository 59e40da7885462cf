//! The immutable model of a UVMS, built and validated from a [`ModelSpec`].
//!
//! Bodies: index 0 is the vehicle (floating base, frame at its centre of buoyancy), index
//! `i ≥ 1` the link moved by joint `i` (frame = joint frame). Generalised coordinates are
//! reduced to the *free* DOFs: ζ = [ν_free, q̇] (`ndof = nfree_vehicle + njoints`), with the
//! vehicle's non-free body velocities held at zero.

pub mod allocation;
pub mod hydro;
pub mod presets;
pub mod spec;
pub mod thrusters;
pub mod urdf;

use crate::error::{ArgumentError, ModelError};
use crate::model::hydro::{cylinder_added_mass, Cylinder};
use crate::model::spec::ModelSpec;
use crate::model::thrusters::{Thruster, Thrusters};
use crate::spatial::{rigid_inertia, Pose};
use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3, Vector6};

/// Names of the six vehicle DOFs, in ν order.
pub const DOF_NAMES: [&str; 6] = ["surge", "sway", "heave", "roll", "pitch", "yaw"];

/// Fluid and gravity.
#[derive(Clone, Debug, PartialEq)]
pub struct Environment {
    /// ρ, kg/m³.
    pub rho: f64,
    /// g, m/s² (along +z, NED).
    pub g: f64,
    /// Current velocity, earth frame, m/s.
    pub current: Vector3<f64>,
}

/// Inertial and hydrostatic properties of one body, in its own frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// Mass, kg (payload included for the last link).
    pub mass: f64,
    /// Centre of gravity, m.
    pub com: Vector3<f64>,
    /// Displaced volume, m³.
    pub volume: f64,
    /// Centre of buoyancy, m.
    pub cob: Vector3<f64>,
    /// Rigid-body spatial inertia at the frame origin (linear-first).
    pub inertia_rb: Matrix6<f64>,
    /// Added-mass matrix at the frame origin (linear-first, symmetric PSD).
    pub added_mass: Matrix6<f64>,
    /// `inertia_rb + added_mass` (derived: read it with [`Body::inertia`]).
    pub(crate) inertia: Matrix6<f64>,
}

impl Body {
    /// The body's total spatial inertia at its frame origin, `inertia_rb + added_mass`
    /// (6 x 6, linear-first, body frame).
    pub fn inertia(&self) -> &Matrix6<f64> {
        &self.inertia
    }
}

/// A per-environment variation of a model (see [`Model::apply_variation`]).
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct Variation {
    /// Payload added at the tool-frame origin, kg and m³.
    pub payload_mass: f64,
    pub payload_volume: f64,
    /// Factor on the vehicle's linear and quadratic damping.
    pub damping_scale: f64,
    /// Factor on every body's added mass.
    pub added_mass_scale: f64,
    /// Factor on every link's cross-flow drag coefficient.
    pub link_drag_scale: f64,
    /// Current, earth frame, m/s.
    pub current: Vector3<f64>,
}

impl Default for Variation {
    fn default() -> Self {
        Self {
            payload_mass: 0.0,
            payload_volume: 0.0,
            damping_scale: 1.0,
            added_mass_scale: 1.0,
            link_drag_scale: 1.0,
            current: Vector3::zeros(),
        }
    }
}

/// A revolute joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    /// Joint frame at q = 0 in the parent frame.
    pub origin: Pose,
    /// Unit axis in the joint frame.
    pub axis: Vector3<f64>,
    /// Limits, rad.
    pub lower: f64,
    pub upper: f64,
    /// Torque bound, N·m.
    pub max_torque: f64,
    /// Viscous joint friction b ≥ 0 (torque −b q̇), N·m·s/rad.
    pub damping: f64,
    /// Derived: the origin's x and z, m, when its rotation is exactly the identity (the
    /// usual case), for the in-plane kinematics' shortcut; `None` otherwise.
    pub(crate) origin_offset_xz: Option<(f64, f64)>,
}

/// The UVMS model. Cheap to clone; never mutated while simulating.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// The description this model was built from (for `to_toml`; read it with
    /// [`Model::spec`]: the other fields are derived from it).
    pub(crate) spec: ModelSpec,
    pub env: Environment,
    pub bodies: Vec<Body>,
    /// Shared by the clones of a model (a batch's environments vary only the bodies,
    /// cylinders, damping and current): one copy in the cache for all of them.
    pub joints: std::sync::Arc<[Joint]>,
    /// Link cylinders (index `i` belongs to body `i + 1`).
    pub cylinders: Vec<Cylinder>,
    /// Vehicle linear damping −diag(X_u ...), ≥ 0.
    pub linear_damping: Vector6<f64>,
    /// Vehicle quadratic damping −diag(X_u|u| ...), ≥ 0.
    pub quadratic_damping: Vector6<f64>,
    /// Indices (0..6, ν order) of the free vehicle DOFs, increasing.
    pub free_vehicle: Vec<usize>,
    /// End-effector frame in the last link frame (vehicle frame when there is no arm).
    pub tip: Pose,
    /// Shared by the clones of a model, as `joints`.
    pub thrusters: std::sync::Arc<Thrusters>,
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::from(a)
}

fn m3(a: [[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| a[i][j])
}

/// Largest magnitude of any number in a model description (SI): far beyond any real
/// vehicle, small enough that every derived quantity (M ~ m L², drag ~ ρ D L⁴ ω², the
/// thrusters' power) stays finite in f64.
pub const MAX_MAGNITUDE: f64 = 1e9;
/// Smallest value of a strictly positive quantity (a divisor somewhere: a diameter, a mass,
/// a density).
pub const MIN_POSITIVE: f64 = 1e-9;

fn finite(key: &str, xs: &[f64]) -> Result<(), ModelError> {
    match xs
        .iter()
        .find(|x| !(x.is_finite() && x.abs() <= MAX_MAGNITUDE))
    {
        None => Ok(()),
        Some(x) => Err(ModelError::new(
            key,
            format!("must be finite numbers of magnitude <= {MAX_MAGNITUDE:e}, got {x:?}"),
        )),
    }
}

fn positive(key: &str, x: f64) -> Result<(), ModelError> {
    if x.is_finite() && (MIN_POSITIVE..=MAX_MAGNITUDE).contains(&x) {
        Ok(())
    } else {
        Err(ModelError::new(
            key,
            format!("must be in [{MIN_POSITIVE:e}, {MAX_MAGNITUDE:e}], got {x:?}"),
        ))
    }
}

fn non_negative(key: &str, xs: &[f64]) -> Result<(), ModelError> {
    finite(key, xs)?;
    match xs.iter().find(|x| **x < 0.0) {
        Some(x) => Err(ModelError::new(key, format!("must be ≥ 0, got {x}"))),
        None => Ok(()),
    }
}

fn unit(key: &str, a: [f64; 3]) -> Result<Vector3<f64>, ModelError> {
    finite(key, &a)?;
    let v = v3(a);
    if (v.norm() - 1.0).abs() > 1e-6 {
        return Err(ModelError::new(
            key,
            format!("must be a unit vector (norm 1), got norm {:.6}", v.norm()),
        ));
    }
    Ok(v.normalize())
}

/// A physical rotational inertia about the centre of mass: symmetric, positive definite,
/// principal moments obeying the triangle inequality.
fn rotational_inertia(key: &str, a: [[f64; 3]; 3]) -> Result<Matrix3<f64>, ModelError> {
    finite(key, a.as_flattened())?;
    let m = m3(a);
    let scale = m.norm().max(1e-300);
    if (m - m.transpose()).norm() > 1e-9 * scale {
        return Err(ModelError::new(key, "must be a symmetric 3x3 matrix"));
    }
    let e = SymmetricEigen::new(m).eigenvalues;
    if e.iter().any(|x| *x <= 0.0) {
        return Err(ModelError::new(
            key,
            format!(
                "must be positive definite, eigenvalues {:.4e} {:.4e} {:.4e}",
                e[0], e[1], e[2]
            ),
        ));
    }
    let tol = 1e-9 * scale;
    if e[0] + e[1] < e[2] - tol || e[1] + e[2] < e[0] - tol || e[0] + e[2] < e[1] - tol {
        return Err(ModelError::new(
            key,
            "principal moments violate the triangle inequality (not a physical body)",
        ));
    }
    Ok(m)
}

impl Body {
    /// This body with a point mass `mass` (kg) and a displaced volume `volume` (m³) added
    /// at `at` (body frame): mass, centre of gravity, rigid inertia, volume and centre of
    /// buoyancy are updated; the added mass is unchanged.
    pub fn with_point_load(&self, mass: f64, volume: f64, at: &Vector3<f64>) -> Body {
        let mut b = *self;
        if mass > 0.0 {
            // The rigid spatial inertia at the frame origin is additive.
            b.inertia_rb += rigid_inertia(mass, at, &Matrix3::zeros());
            b.com = (b.com * b.mass + at * mass) / (b.mass + mass);
            b.mass += mass;
        }
        if volume > 0.0 {
            b.cob = (b.cob * b.volume + at * volume) / (b.volume + volume);
            b.volume += volume;
        }
        b.inertia = b.inertia_rb + b.added_mass;
        b
    }
}

impl Model {
    /// Parse and validate a TOML description. `source` names it in error messages.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Model, ModelError> {
        Self::from_toml_str_with_warnings(text, source).map(|(m, _)| m)
    }

    /// [`Model::from_toml_str`], with the warnings of a `[urdf]` arm's import (branches
    /// merged, an arm replaced).
    pub fn from_toml_str_with_warnings(
        text: &str,
        source: &str,
    ) -> Result<(Model, Vec<String>), ModelError> {
        let syntax = |e: toml::de::Error| ModelError {
            source_name: source.into(),
            key: table_at(text, e.span()),
            message: e.message().trim().to_string() + &line_hint(text, e.span()),
        };
        let de = toml::Deserializer::parse(text).map_err(syntax)?;
        // serde_path_to_error names the field a type error is in (`links[1].mass`), where
        // the TOML error alone gives only a span.
        let spec: ModelSpec = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            ModelError {
                source_name: source.into(),
                key: if path.is_empty() || path == "." {
                    table_at(text, inner.span())
                } else {
                    path
                },
                message: inner.message().trim().to_string() + &line_hint(text, inner.span()),
            }
        })?;
        let dir = std::path::Path::new(source)
            .parent()
            .filter(|d| !d.as_os_str().is_empty() && std::path::Path::new(source).is_file())
            .unwrap_or(std::path::Path::new("."));
        let out = crate::model::urdf::expand(spec, dir)?;
        let model = Model::from_spec(out.spec).map_err(|e| e.in_source(source))?;
        Ok((model, out.warnings))
    }

    /// A model from the URDF text `text` (`source` names it) under `opts`
    /// ([`crate::model::urdf`]), with the warnings of what was merged or dropped.
    pub fn from_urdf_str(
        text: &str,
        source: &str,
        opts: &crate::model::urdf::UrdfOptions,
    ) -> Result<(Model, Vec<String>), ModelError> {
        let out = crate::model::urdf::spec_from_urdf(text, source, opts)?;
        let model = Model::from_spec(out.spec).map_err(|e| e.in_source(source))?;
        Ok((model, out.warnings))
    }

    /// Read, parse and validate a TOML file.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Model, ModelError> {
        Self::from_toml_file_with_warnings(path).map(|(m, _)| m)
    }

    /// [`Model::from_toml_file`] with the warnings of a `[urdf]` arm's import.
    pub fn from_toml_file_with_warnings(
        path: &std::path::Path,
    ) -> Result<(Model, Vec<String>), ModelError> {
        let source = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError {
            source_name: source.clone(),
            key: String::new(),
            message: format!("cannot read file: {e}"),
        })?;
        Model::from_toml_str_with_warnings(&text, &source)
    }

    /// A shipped preset by name (see [`crate::model::presets::PRESETS`]).
    pub fn preset(name: &str) -> Result<Model, ModelError> {
        let text = crate::model::presets::preset_text(name).ok_or_else(|| ModelError {
            source_name: "presets".into(),
            key: name.into(),
            message: format!(
                "unknown preset; available: {}",
                crate::model::presets::PRESETS
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        })?;
        Model::from_toml_str(text, &format!("preset:{name}"))
    }

    /// The TOML text of this model's description (round-trips through `from_toml_str`).
    pub fn to_toml(&self) -> String {
        toml::to_string(&self.spec).expect("a validated ModelSpec always serialises")
    }

    /// Validate a description and build the model.
    pub fn from_spec(spec: ModelSpec) -> Result<Model, ModelError> {
        if spec.urdf.is_some() {
            return Err(ModelError::new(
                "urdf",
                "a URDF arm is expanded when a file is loaded (Model::from_toml_file or \
                 from_toml_str), not by from_spec",
            ));
        }
        let e = &spec.environment;
        positive("environment.water_density", e.water_density)?;
        positive("environment.gravity", e.gravity)?;
        finite("environment.current", &e.current)?;
        let env = Environment {
            rho: e.water_density,
            g: e.gravity,
            current: v3(e.current),
        };

        // Vehicle.
        let v = &spec.vehicle;
        positive("vehicle.mass", v.mass)?;
        let vi = rotational_inertia("vehicle.inertia", v.inertia)?;
        finite("vehicle.center_of_gravity", &v.center_of_gravity)?;
        non_negative("vehicle.displaced_volume", &[v.displaced_volume])?;
        let ma = Matrix6::from_fn(|i, j| v.added_mass[i][j]);
        finite("vehicle.added_mass", ma.as_slice())?;
        let scale = ma.norm().max(1e-300);
        if (ma - ma.transpose()).norm() > 1e-9 * scale {
            return Err(ModelError::new(
                "vehicle.added_mass",
                "must be symmetric (an ideal-fluid added-mass matrix is)",
            ));
        }
        if SymmetricEigen::new(ma).eigenvalues.min() < -1e-9 * scale {
            return Err(ModelError::new(
                "vehicle.added_mass",
                "must be positive semidefinite (entries are −X_u̇ etc., positive)",
            ));
        }
        non_negative("vehicle.linear_damping", &v.linear_damping)?;
        non_negative("vehicle.quadratic_damping", &v.quadratic_damping)?;
        let mut free_vehicle = Vec::new();
        for name in &v.free_dofs {
            match DOF_NAMES.iter().position(|n| n == name) {
                Some(i) if !free_vehicle.contains(&i) => free_vehicle.push(i),
                Some(_) => {
                    return Err(ModelError::new(
                        "vehicle.free_dofs",
                        format!("`{name}` is listed twice"),
                    ))
                }
                None => {
                    return Err(ModelError::new(
                        "vehicle.free_dofs",
                        format!("unknown DOF `{name}`; expected any of {DOF_NAMES:?}"),
                    ))
                }
            }
        }
        free_vehicle.sort_unstable();
        if let Some(h) = v.hull_size {
            finite("vehicle.hull_size", &h)?;
            if h.iter().any(|x| *x <= 0.0) {
                return Err(ModelError::new(
                    "vehicle.hull_size",
                    format!("must be [length, width, height] > 0, got {h:?}"),
                ));
            }
        }

        let mut bodies = vec![Body {
            mass: v.mass,
            com: v3(v.center_of_gravity),
            volume: v.displaced_volume,
            cob: Vector3::zeros(),
            inertia_rb: Matrix6::zeros(),
            added_mass: ma,
            inertia: Matrix6::zeros(),
        }];
        let mut body_inertias = vec![vi];

        // Arm.
        let mut joints = Vec::new();
        let mut cylinders = Vec::new();
        let mut ca = Vec::new();
        for (k, l) in spec.links.iter().enumerate() {
            let key = |f: &str| format!("links[{k}].{f}");
            finite(&key("joint_origin_xyz"), &l.joint_origin_xyz)?;
            finite(&key("joint_origin_rpy"), &l.joint_origin_rpy)?;
            let axis = unit(&key("joint_axis"), l.joint_axis)?;
            finite(&key("joint_limits"), &l.joint_limits)?;
            if l.joint_limits[0] >= l.joint_limits[1] {
                return Err(ModelError::new(
                    key("joint_limits"),
                    format!(
                        "must be [lower, upper] with lower < upper, got {:?}",
                        l.joint_limits
                    ),
                ));
            }
            positive(&key("max_torque"), l.max_torque)?;
            non_negative(&key("joint_damping"), &[l.joint_damping])?;
            positive(&key("length"), l.length)?;
            let dir = unit(&key("direction"), l.direction)?;
            positive(&key("mass"), l.mass)?;
            finite(&key("center_of_mass"), &l.center_of_mass)?;
            let li = rotational_inertia(&key("inertia"), l.inertia)?;
            positive(&key("diameter"), l.diameter)?;
            let cyl_volume = std::f64::consts::PI * l.diameter * l.diameter / 4.0 * l.length;
            let volume = l.displaced_volume.unwrap_or(cyl_volume);
            if l.displaced_volume.is_some() {
                non_negative(&key("displaced_volume"), &[volume])?;
            } else {
                // Derived from the cylinder: name what the file set.
                non_negative(
                    &format!(
                        "{} (displaced_volume = π/4 diameter² length, not given)",
                        key("diameter")
                    ),
                    &[volume],
                )?;
            }
            let cob = l
                .center_of_buoyancy
                .map(v3)
                .unwrap_or(dir * (l.length / 2.0));
            finite(&key("center_of_buoyancy"), cob.as_slice())?;
            non_negative(&key("drag_coefficient"), &[l.drag_coefficient])?;
            non_negative(
                &key("skin_friction_coefficient"),
                &[l.skin_friction_coefficient],
            )?;
            non_negative(&key("added_mass_coefficient"), &[l.added_mass_coefficient])?;
            non_negative(
                &key("axial_added_mass_coefficient"),
                &[l.axial_added_mass_coefficient],
            )?;
            let origin = Pose::from_xyz_rpy(l.joint_origin_xyz, l.joint_origin_rpy);
            joints.push(Joint {
                name: l.name.clone(),
                origin_offset_xz: (origin.rot == Matrix3::identity())
                    .then_some((origin.pos.x, origin.pos.z)),
                origin,
                axis,
                lower: l.joint_limits[0],
                upper: l.joint_limits[1],
                max_torque: l.max_torque,
                damping: l.joint_damping,
            });
            cylinders.push(Cylinder {
                dir,
                length: l.length,
                diameter: l.diameter,
                drag_coefficient: l.drag_coefficient,
                skin_friction_coefficient: l.skin_friction_coefficient,
            });
            ca.push((l.added_mass_coefficient, l.axial_added_mass_coefficient));
            bodies.push(Body {
                mass: l.mass,
                com: v3(l.center_of_mass),
                volume,
                cob,
                inertia_rb: Matrix6::zeros(),
                added_mass: Matrix6::zeros(),
                inertia: Matrix6::zeros(),
            });
            body_inertias.push(li);
        }
        for (k, c) in cylinders.iter().enumerate() {
            bodies[k + 1].added_mass = cylinder_added_mass(c, ca[k].0, ca[k].1, env.rho);
        }

        let tip = match (&spec.end_effector, cylinders.last()) {
            (Some(ee), _) => {
                finite("end_effector.origin_xyz", &ee.origin_xyz)?;
                finite("end_effector.origin_rpy", &ee.origin_rpy)?;
                Pose::from_xyz_rpy(ee.origin_xyz, ee.origin_rpy)
            }
            (None, Some(c)) => Pose::new(Matrix3::identity(), c.dir * c.length),
            (None, None) => Pose::identity(),
        };

        for (b, i) in bodies.iter_mut().zip(body_inertias.iter()) {
            b.inertia_rb = rigid_inertia(b.mass, &b.com, i);
            b.inertia = b.inertia_rb + b.added_mass;
        }
        // Payload: a point mass (and volume) at the end-effector origin of the last body.
        let p = &spec.payload;
        non_negative("payload.mass", &[p.mass])?;
        non_negative("payload.displaced_volume", &[p.displaced_volume])?;
        let last = bodies.len() - 1;
        bodies[last] = bodies[last].with_point_load(p.mass, p.displaced_volume, &tip.pos);

        let mut list = Vec::new();
        for (k, t) in spec.thrusters.iter().enumerate() {
            let key = |f: &str| format!("thrusters[{k}].{f}");
            finite(&key("position"), &t.position)?;
            let direction = unit(&key("direction"), t.direction)?;
            positive(&key("max_thrust"), t.max_thrust)?;
            let min = t.min_thrust.unwrap_or(-t.max_thrust);
            finite(&key("min_thrust"), &[min])?;
            if min > 0.0 {
                return Err(ModelError::new(
                    key("min_thrust"),
                    "must be ≤ 0 (reverse thrust)",
                ));
            }
            positive(&key("propeller_diameter"), t.propeller_diameter)?;
            list.push(Thruster {
                name: t.name.clone(),
                position: v3(t.position),
                direction,
                max_thrust: t.max_thrust,
                min_thrust: min,
                disk_area: std::f64::consts::PI * t.propeller_diameter.powi(2) / 4.0,
            });
        }
        let thrusters = Thrusters::new(list, &free_vehicle)?;

        Ok(Model {
            env,
            linear_damping: Vector6::from(v.linear_damping),
            quadratic_damping: Vector6::from(v.quadratic_damping),
            free_vehicle,
            bodies,
            joints: joints.into(),
            cylinders,
            tip,
            thrusters: thrusters.into(),
            spec,
        })
    }

    /// Number of joints n.
    /// η = [x, y, z, φ, θ, ψ] (m, rad) from 6 values or from the free DOFs' values alone
    /// (`values`), and whether all 6 were given. Six values must leave the rotations that
    /// are not free at 0. `field` names the argument in the error.
    pub fn full_eta(&self, values: &[f64], field: &str) -> Result<([f64; 6], bool), ArgumentError> {
        const NAMES: [&str; 6] = ["x", "y", "z", "phi", "theta", "psi"];
        let nf = self.nfree_vehicle();
        let mut eta = [0.0; 6];
        if values.len() == 6 {
            eta.copy_from_slice(values);
            if let Some(i) = (3..6).find(|i| !self.free_vehicle.contains(i) && eta[*i] != 0.0) {
                return Err(ArgumentError {
                    field: field.into(),
                    message: format!(
                        "element {i} ({}) is {} but that rotation is not free in model '{}' \
                         (expected 0)",
                        NAMES[i], eta[i], self.spec.name
                    ),
                });
            }
            Ok((eta, true))
        } else if values.len() == nf {
            for (k, &i) in self.free_vehicle.iter().enumerate() {
                eta[i] = values[k];
            }
            Ok((eta, false))
        } else {
            Err(ArgumentError {
                field: field.into(),
                message: format!(
                    "expected 6 values or the {nf} free ones, got {}",
                    values.len()
                ),
            })
        }
    }

    pub fn njoints(&self) -> usize {
        self.joints.len()
    }

    /// Number of free vehicle DOFs.
    pub fn nfree_vehicle(&self) -> usize {
        self.free_vehicle.len()
    }

    /// The description this model was built from: `Model::from_spec(m.spec().clone())`
    /// rebuilds it exactly.
    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// Number of generalised velocities ζ = [ν_free, q̇].
    pub fn ndof(&self) -> usize {
        self.free_vehicle.len() + self.joints.len()
    }

    /// Index in the full velocity [ν (6), q̇ (n)] of reduced DOF `k`.
    #[inline]
    pub fn full_index(&self, k: usize) -> usize {
        let nf = self.free_vehicle.len();
        if k < nf {
            self.free_vehicle[k]
        } else {
            6 + k - nf
        }
    }

    /// The same model with another payload (mass kg, displaced volume m³) at the tip.
    pub fn with_payload(&self, mass: f64, volume: f64) -> Result<Model, ModelError> {
        let mut spec = self.spec.clone();
        spec.payload.mass = mass;
        spec.payload.displaced_volume = volume;
        Model::from_spec(spec)
    }

    /// Overwrite this model's variable parameters with `base`'s, varied by `v` (payload,
    /// hydrodynamic scales, current), without allocating. `self` must be a clone of `base`
    /// (same structure). `spec` is left as `base`'s: a varied model is a simulation
    /// instance, not a description to write back.
    pub fn apply_variation(&mut self, base: &Model, v: &Variation) {
        self.env.current = v.current;
        self.linear_damping = base.linear_damping * v.damping_scale;
        self.quadratic_damping = base.quadratic_damping * v.damping_scale;
        for (b, bb) in self.bodies.iter_mut().zip(base.bodies.iter()) {
            *b = *bb;
            b.added_mass = bb.added_mass * v.added_mass_scale;
            b.inertia = b.inertia_rb + b.added_mass;
        }
        let last = self.bodies.len() - 1;
        self.bodies[last] =
            self.bodies[last].with_point_load(v.payload_mass, v.payload_volume, &base.tip.pos);
        for (c, cb) in self.cylinders.iter_mut().zip(base.cylinders.iter()) {
            c.drag_coefficient = cb.drag_coefficient * v.link_drag_scale;
        }
    }

    /// Total dry mass (kg) and displaced volume (m³) of the whole system.
    pub fn totals(&self) -> (f64, f64) {
        self.bodies
            .iter()
            .fold((0.0, 0.0), |(m, v), b| (m + b.mass, v + b.volume))
    }
}

/// The TOML table (`[vehicle]`, `[[links]]` ...) that a byte span of `text` falls in.
fn table_at(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    let end = span.map(|s| s.start.min(text.len())).unwrap_or(0);
    text[..end]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| l.split('#').next().unwrap_or(l).trim().to_string())
        .unwrap_or_else(|| "(top level)".into())
}

/// "(line L, column C)" for a byte span of `text`.
fn line_hint(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    match span {
        Some(s) if s.start <= text.len() => {
            let before = &text[..s.start];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map(|i| i + 1).unwrap_or(0) + 1;
            format!(" (line {line}, column {col})")
        }
        _ => String::new(),
    }
}
