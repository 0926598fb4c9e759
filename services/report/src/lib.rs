//! Files from plant-model analyses: CSV tables, PNG plots and the case-study
//! report that compares this model with the paper's published results.
//!
//! Computation stays in `repoint-plant`; this crate only runs analyses and
//! writes what they return.

pub mod case_study;
pub mod plot;
pub mod rail_inertia;
pub mod trace;

pub use case_study::CaseStudy;
pub use trace::Trace;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{0}")]
    Model(#[from] repoint_plant::ParamError),
    /// A simulated throw left the model's validity: not a result to report.
    #[error("a simulated throw failed: {0}")]
    Throw(#[from] repoint_plant::SimFailure),
    /// The reason is the source (shown after the path in a chain of errors).
    #[error("cannot write {path}")]
    Io { path: String, source: std::io::Error },
    #[error("plotting failed: {0}")]
    Plot(String),
    #[error("{0}")]
    Font(String),
}

/// Write `text` to `path`, naming the path on failure.
pub fn write_text(path: &std::path::Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}
