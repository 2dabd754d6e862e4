//! CLI errors and their exit status: bad input and a refused role exit 2, anything else 1.

pub use magtrack_core::InputError;

/// Why a command failed, which sets its exit status ([`CliError::exit_code`]).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input: a file, key or value the command refuses.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Anything else that stopped the command, e.g. an output it could not write.
    #[error("{0}")]
    Runtime(String),
    /// A role another process holds (a sensor's driver, a rig's tracker).
    #[error("{0}")]
    Refused(String),
}

impl CliError {
    /// The process's exit status: 2 for bad input or a refused role, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) | CliError::Refused(_) => 2,
            CliError::Runtime(_) => 1,
        }
    }

    /// A [`CliError::Runtime`] carrying `message`'s text.
    pub fn runtime(message: impl std::fmt::Display) -> Self {
        CliError::Runtime(message.to_string())
    }
}

/// The result of a command.
pub type Result<T> = std::result::Result<T, CliError>;
