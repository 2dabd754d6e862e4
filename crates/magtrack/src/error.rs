//! CLI errors and their exit status: bad input and a refused role exit 2, anything else 1.

pub use magtrack_core::InputError;

#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error("{0}")]
    Runtime(String),
    /// A role another process holds (a sensor's driver, a rig's tracker).
    #[error("{0}")]
    Refused(String),
}

impl CliError {
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) | CliError::Refused(_) => 2,
            CliError::Runtime(_) => 1,
        }
    }

    pub fn runtime(message: impl std::fmt::Display) -> Self {
        CliError::Runtime(message.to_string())
    }
}

pub type Result<T> = std::result::Result<T, CliError>;
