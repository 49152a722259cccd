//! What a test does when something it needs is missing here: a GPU adapter, the team's shared
//! meshes (`../shared`, present in the team's sessions and in CI, not in a user's clone), or the
//! other languages' toolchains the C ABI's samples are built and run with.
//!
//! With the requirement's variable set (`FISSURE_REQUIRE_GPU=1`, `FISSURE_REQUIRE_SHARED=1`,
//! `FISSURE_REQUIRE_TOOLCHAINS=1`; `.ci/run` sets all three) a missing requirement fails the test. Without it the test skips, and
//! says so on the process's standard error directly, past the test harness's output capture,
//! so that a skip is seen in every `cargo test` run and never passes unnoticed.

use std::io::Write as _;

/// Something a test may need that a machine may lack.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Requirement {
    /// A wgpu adapter (lavapipe counts).
    GpuAdapter,
    /// The team's shared meshes beside the checkout (`../shared/meshes`).
    SharedData,
    /// A toolchain of another language for the C ABI's samples: a C compiler (`cc`), Python 3
    /// with numpy, Mono's C# compiler and runtime (`mcs`, `mono`).
    Toolchain,
}

impl Requirement {
    /// The variable that turns a skip into a failure.
    pub const fn variable(self) -> &'static str {
        match self {
            Requirement::GpuAdapter => "FISSURE_REQUIRE_GPU",
            Requirement::SharedData => "FISSURE_REQUIRE_SHARED",
            Requirement::Toolchain => "FISSURE_REQUIRE_TOOLCHAINS",
        }
    }

    /// Whether a missing requirement must fail (its variable is set and not "0").
    pub fn required(self) -> bool {
        std::env::var(self.variable()).is_ok_and(|v| !v.is_empty() && v != "0")
    }
}

/// Reports that `test` cannot run because `what` is missing: panics when the requirement is
/// required, else writes `SKIPPED <test>: <what>` to standard error (uncaptured) and returns,
/// for the caller to return early.
///
/// # Panics
/// When [`Requirement::required`] holds.
pub fn missing(req: Requirement, test: &str, what: &str) {
    if req.required() {
        panic!("{test}: {what}, and {}=1 requires it", req.variable());
    }
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {what} (set {}=1 to make this a failure)", req.variable());
}
