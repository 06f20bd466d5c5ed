//! Plants: the `StateSpace` type, built-in models (one file each), user model files, the
//! ISA atmosphere and gusts. Everything here is a pure function of its parameters.

pub mod atmosphere;
pub mod citation;
pub mod file;
pub mod gust;
pub mod hexacopter;
mod json_tokens;
pub mod npz;
pub mod plant;
pub mod state_space;
pub mod transport_gla;

pub use plant::{Actuation, ModelFamily, ParamInfo, Plant, Units};
pub use state_space::{MAX_ENTRY, StateSpace};
use transport_gla::Aero;

/// Errors building or reading a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// No built-in model of that name.
    #[error("unknown model `{name}`; built-in models are: {known}")]
    Unknown {
        /// The name asked for.
        name: String,
        /// The names available.
        known: String,
    },
    /// A model file could not be read or parsed.
    #[error("model file {path}: {message}")]
    File {
        /// Path of the file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A model is inconsistent (sizes, non-finite entries, bad parameter values).
    #[error("{0}")]
    Invalid(String),
}

/// Names of the built-in models.
pub const BUILTIN: &[&str] =
    &["citation", "hexacopter_linear", "transport_gla", "transport_gla_quasi_steady"];

/// Looks up a built-in model family by name.
pub fn builtin(name: &str) -> Result<Box<dyn ModelFamily>, ModelError> {
    match name {
        "citation" => Ok(Box::new(citation::Citation::default())),
        "hexacopter_linear" => Ok(Box::new(hexacopter::Hexacopter::default())),
        "transport_gla" => Ok(Box::new(transport_gla::TransportGla::new(Aero::Unsteady))),
        "transport_gla_quasi_steady" => {
            Ok(Box::new(transport_gla::TransportGla::new(Aero::QuasiSteady)))
        }
        _ => Err(ModelError::Unknown { name: name.into(), known: BUILTIN.join(", ") }),
    }
}
