//! Golden per-step records of the built-in contact scenes on the CPU (the f64 reference).
//!
//! Protects the CPU step against any change of its result, to the bit: every field of every
//! step's report except the wall-clock phase times (the scene's and the implicit step's; CG iterations and residuals, reactions and
//! torques per group, largest displacement, contact captures and releases, removed elements,
//! orphan nodes), plus the bits of the final positions. A refactor must leave these files
//! unchanged; a deliberate change of the numerics regenerates them with `UPDATE_GOLDEN=1 cargo
//! test --release --test golden_steps` and says why in its commit.
//!
//! The records were written by the code before the step-contract restructure (issue 10) and are
//! compared exactly: the CPU path is deterministic (fixed summation orders, no atomics), on any
//! thread count.

use std::fmt::Write as _;
use std::path::PathBuf;

use fissure::backend::BackendKind;
use fissure::pipeline::ScenePipeline;

/// Runs `scene` for `steps` steps on the CPU and returns one JSON line per step (report without
/// phase times) and a last line with an FNV-1a hash of the final positions' bits.
fn record(scene: &str, steps: usize) -> String {
    let spec = fissure::scenes::built_in(scene, 1.0).expect("built-in scene").expect("scene builds");
    let (mut pipeline, fallback) = ScenePipeline::new(spec, BackendKind::Cpu).expect("pipeline");
    assert!(fallback.is_none());
    let mut out = String::new();
    for _ in 0..steps {
        let report = pipeline.step().expect("step");
        let mut value = serde_json::to_value(&report).expect("report serialises");
        value.as_object_mut().expect("scene report").remove("phases");
        let step = value.get_mut("step").and_then(|s| s.as_object_mut()).expect("step report");
        step.remove("phases");
        writeln!(out, "{value}").expect("write to string");
    }
    let x = pipeline.positions().expect("positions");
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for v in x.iter() {
        for b in v.to_bits().to_le_bytes() {
            hash ^= u64::from(b);
            hash = hash.wrapping_mul(0x0100_0000_01b3);
        }
    }
    writeln!(out, "positions {} fnv1a {hash:016x}", x.len()).expect("write to string");
    out
}

fn check(scene: &str, steps: usize) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden").join(format!("{scene}.jsonl"));
    let got = record(scene, steps);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::create_dir_all(path.parent().expect("golden folder")).expect("create tests/golden");
        std::fs::write(&path, &got).expect("write golden");
        eprintln!("wrote {}", path.display());
        return;
    }
    let want = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (generate it with UPDATE_GOLDEN=1)", path.display()));
    for (i, (g, w)) in got.lines().zip(want.lines()).enumerate() {
        assert_eq!(g, w, "{scene}: line {} of {} differs from the golden record", i + 1, path.display());
    }
    assert_eq!(got.lines().count(), want.lines().count(), "{scene}: line count differs from {}", path.display());
}

/// Blunt dissection: contact, fracture with singularity avoidance, orphan nodes (fracture starts
/// near step 25 and peaks near step 60).
#[test]
fn blunt_dissection_cpu_steps_match_golden_record() {
    check("blunt-dissection", 120);
}

/// Brain retraction: contact on a keyframed path, no fracture stage.
#[test]
fn brain_retraction_cpu_steps_match_golden_record() {
    check("brain-retraction", 150);
}
