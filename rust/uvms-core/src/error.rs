//! The crate's errors, one type per subject: a model (file or value), a dynamics evaluation,
//! the control stack, the RL task and its batch; [`UnknownName`] for a name that is not
//! one of a fixed set. Every message names the field (or key) and what was expected.

/// A model file or value that is not what it must be. `source` names the file (or
/// `<string>`/`preset:NAME`), `key` the dotted TOML key, `message` what was expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{source_name}: `{key}`: {message}")]
pub struct ModelError {
    pub source_name: String,
    pub key: String,
    pub message: String,
}

impl ModelError {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            source_name: "<model>".into(),
            key: key.into(),
            message: message.into(),
        }
    }

    /// Name the file or string the model came from.
    pub fn in_source(mut self, source: &str) -> Self {
        self.source_name = source.into();
        self
    }
}

/// A value given to an API function that is not what it must be: `field` names it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ArgumentError {
    pub field: String,
    pub message: String,
}

/// Failure of a dynamics evaluation (never a panic).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    /// A step split into no substeps.
    #[error("substeps: expected an integer >= 1, got 0")]
    NoSubsteps,
    #[error("the mass matrix is not positive definite at this configuration")]
    NotPositiveDefinite,
    #[error("the state became non-finite")]
    NonFinite,
}

/// A failure of the control stack (never a panic).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// A configuration value is not what it must be: `field` names it.
    #[error("`{field}`: {message}")]
    Config { field: String, message: String },
    /// The damped task matrix J Jᵀ + λ² I could not be factorised (λ = 0 at a singularity).
    #[error("the task Jacobian is singular and the damping is zero")]
    Singular,
    /// A plant or reference evaluation failed.
    #[error(transparent)]
    Dynamics(#[from] DynamicsError),
    /// A model could not be built (e.g. the plant with its payload).
    #[error(transparent)]
    Model(#[from] ModelError),
}

impl ControlError {
    pub fn config(field: impl Into<String>, message: impl Into<String>) -> Self {
        ControlError::Config {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Check that `v` has `len` finite entries that satisfy `ok`; `what` says what they must be.
pub(crate) fn check_vec(
    field: &str,
    v: &[f64],
    len: usize,
    ok: impl Fn(f64) -> bool,
    what: &str,
) -> Result<(), ControlError> {
    if v.len() != len {
        return Err(ControlError::config(
            field,
            format!("expected {len} values ({what}), got {}", v.len()),
        ));
    }
    match v.iter().position(|x| !(x.is_finite() && ok(*x))) {
        Some(i) => Err(ControlError::config(
            field,
            format!("element {i} is {}; expected {what}", v[i]),
        )),
        None => Ok(()),
    }
}

pub(crate) fn check_scalar(
    field: &str,
    x: f64,
    ok: impl Fn(f64) -> bool,
    what: &str,
) -> Result<(), ControlError> {
    if x.is_finite() && ok(x) {
        Ok(())
    } else {
        Err(ControlError::config(
            field,
            format!("got {x}; expected {what}"),
        ))
    }
}

/// A name that is not one of a fixed set (an action mode, an integrator, a method, ...).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("unknown {kind} `{got}`; expected {expected}")]
pub struct UnknownName {
    /// What kind of name (e.g. `action_mode`).
    pub kind: &'static str,
    pub got: String,
    /// The accepted names, as the message lists them.
    pub expected: &'static str,
}

impl UnknownName {
    pub fn new(kind: &'static str, got: &str, expected: &'static str) -> Self {
        Self {
            kind,
            got: got.into(),
            expected,
        }
    }
}

/// A failure of the RL task or its batch: a setting, an argument or a buffer that is not
/// what it must be (`field` names it), or a controller that could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskError {
    /// `field: message`.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// The model cannot run the task.
    #[error("model `{model}`: {message}")]
    Model { model: String, message: String },
    /// The paper's controller could not be built for the model and settings.
    #[error("controller: {0}")]
    Controller(ControlError),
    /// Torque-mode controller actions were asked of environments made without the
    /// controller (the `controller` setting).
    #[error("controller actions need the environments made with the `controller` setting")]
    NeedsController,
    /// Controller actions were asked in a controller mode (`residual`, `nullspace`), where
    /// the controller already acts.
    #[error(
        "controller actions are torque-mode actions; in the residual and nullspace modes the \
         controller already acts (use zero actions)"
    )]
    ControllerMode,
}

impl TaskError {
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        TaskError::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }
}
