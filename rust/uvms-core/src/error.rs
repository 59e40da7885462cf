//! Errors of model construction and of API input validation.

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

/// Failure of a dynamics evaluation (never a panic).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    #[error("the mass matrix is not positive definite at this configuration")]
    NotPositiveDefinite,
    #[error("the state became non-finite")]
    NonFinite,
}
