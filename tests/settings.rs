//! The step settings are declared once (`StepSettings`): a setting reaches the scenario source's
//! `[solver]` table, the package manifest and the backends with no mirror to keep in step.

use fissure::{package, scenario};

const SOURCE: &str = r#"
schema = 1
name = "settings"
units = "mm"
[mesh]
kind = "box"
nodes = [4, 4, 4]
size = [10.0, 10.0, 10.0]
[[materials]]
name = "body"
young_modulus_pa = 1000.0
poisson_ratio = 0.4
density_kg_per_m3 = 1000.0
[[groups]]
name = "base"
select = { plane = { axis = 2, value = 0.0 } }
"#;

/// `gpu_check_every` was added as one field of `StepSettings` (with its default), and
/// `warm_start` / `boundary` were never in the old hand-kept `[solver]` mirror: all three now
/// come from the source and survive the package.
#[test]
fn solver_settings_reach_the_scene_and_survive_the_package() {
    let text =
        format!("{SOURCE}[solver]\ndt_s = 0.01\ngpu_check_every = 3\nwarm_start = false\nboundary = \"rearranged\"\n");
    let spec = scenario::compile(&text, "settings.toml").unwrap_or_else(|e| panic!("{e}"));
    let s = spec.settings;
    assert_eq!((s.dt_s, s.gpu_check_every, s.warm_start), (0.01, 3, false));
    assert_eq!(s.boundary, fissure::BoundaryPath::Rearranged);
    let back = package::from_bytes(&package::to_bytes(&spec), "settings.fsp").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(back.settings, s);
    // Written back by the editor's document, and read again.
    let src = scenario::ScenarioSource::parse(&text, "settings.toml").unwrap_or_else(|e| panic!("{e}"));
    let again = scenario::ScenarioSource::parse(&src.to_toml(), "again.toml").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again.solver, s);
}

/// Sources written before `dt_s` gave the time step in milliseconds; they still compile to the
/// same settings, and giving both is refused with the field named.
#[test]
fn dt_ms_is_still_read_and_both_are_refused() {
    let ms = scenario::compile(&format!("{SOURCE}[solver]\ndt_ms = 20.0\nrel_tol = 1e-5\n"), "old.toml")
        .unwrap_or_else(|e| panic!("{e}"));
    let s = scenario::compile(&format!("{SOURCE}[solver]\ndt_s = 0.02\nrel_tol = 1e-5\n"), "new.toml")
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(ms.settings, s.settings);
    let err = scenario::compile(&format!("{SOURCE}[solver]\ndt_ms = 20.0\ndt_s = 0.02\n"), "both.toml")
        .err()
        .map(|e| e.to_string());
    assert!(err.as_deref().is_some_and(|e| e.starts_with("both.toml") && e.contains("dt_ms")), "{err:?}");
    let err = scenario::compile(&format!("{SOURCE}[solver]\ndt_s = 0.0\n"), "zero.toml").err().map(|e| e.to_string());
    assert!(err.as_deref().is_some_and(|e| e.contains("solver.dt_s")), "{err:?}");
    let err =
        scenario::compile(&format!("{SOURCE}[solver]\nrel_tl = 1e-3\n"), "typo.toml").err().map(|e| e.to_string());
    assert!(err.as_deref().is_some_and(|e| e.contains("rel_tl")), "{err:?}");
}
