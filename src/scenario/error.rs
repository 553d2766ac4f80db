//! Errors of reading and checking a scenario. Each names the file (or built-in) it came from and
//! the field at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{}: cannot read scenario file: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{origin}{}: {}{message}", location(*line, *column), field_prefix(field.as_deref()))]
    Parse {
        origin: String,
        line: Option<usize>,
        column: Option<usize>,
        /// The dotted key at the error's position, when the error sits on a `key = value` line.
        field: Option<String>,
        message: String,
    },
    #[error("{origin}: field `{field}`: {reason}")]
    Invalid {
        origin: String,
        field: String,
        reason: String,
    },
    #[error("no built-in scenario or file named `{name}` (built-ins: {})", available.join(", "))]
    Unknown {
        name: String,
        available: Vec<String>,
    },
}

fn field_prefix(field: Option<&str>) -> String {
    field.map(|f| format!("field `{f}`: ")).unwrap_or_default()
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!(":{l}:{c}"),
        (Some(l), None) => format!(":{l}"),
        _ => String::new(),
    }
}

impl ScenarioError {
    /// The field an error names, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            ScenarioError::Invalid { field, .. } => Some(field),
            ScenarioError::Parse { field, .. } => field.as_deref(),
            _ => None,
        }
    }
}
