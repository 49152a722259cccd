//! The UDP haptic bridge end to end: the example C driver (`examples/haptics-client/replay.c`)
//! is compiled with the system's C compiler and replays a trajectory to `fissure haptics
//! --device udp:0` in real time; the runtime answers with forces, which the client logs.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

#[test]
fn the_c_client_replays_a_trajectory_against_the_runtime() {
    let exe = env!("CARGO_BIN_EXE_fissure");
    let dir = tempfile::tempdir().expect("temporary folder");
    let client = dir.path().join("replay");
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/haptics-client/replay.c");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    // Rust links with the system's C compiler, so it is there wherever this test builds.
    let built = Command::new(&cc)
        .args(["-O2", "-Wall", "-Wextra", "-Werror", "-o"])
        .arg(&client)
        .arg(&source)
        .arg("-lm")
        .status()
        .unwrap_or_else(|e| panic!("running the C compiler {cc:?}: {e}"));
    assert!(built.success(), "the example client compiles without warnings");
    let scene = ["haptics", "blunt-dissection", "--scale", "0.5", "--steps", "80"];
    let trajectory = dir.path().join("trajectory.csv");
    let wrote = Command::new(exe).args(scene).arg("--write-trajectory").arg(&trajectory).status().expect("fissure");
    assert!(wrote.success());
    let out = dir.path().join("out");
    let mut runtime = Command::new(exe)
        .args(scene)
        .args(["--device", "udp:0", "--wait", "30", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .spawn()
        .expect("fissure haptics");
    let mut lines = BufReader::new(runtime.stdout.take().expect("stdout")).lines();
    let port = loop {
        let line = lines.next().expect("the runtime says where it listens").expect("a line");
        if let Some(addr) = line.strip_prefix("listening on ") {
            break addr.rsplit(':').next().expect("a port").to_string();
        }
    };
    let rest = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    let forces = dir.path().join("forces.csv");
    let replay =
        Command::new(&client).args(["127.0.0.1", &port]).arg(&trajectory).arg(&forces).output().expect("replay");
    println!("{}", String::from_utf8_lossy(&replay.stdout));
    assert!(replay.status.success(), "the client got forces back: {}", String::from_utf8_lossy(&replay.stderr));
    assert!(runtime.wait().expect("runtime").success(), "the runtime ran its steps");
    let summary = rest.join().expect("stdout");
    println!("{}", summary.join("\n"));
    let bridge = summary.iter().find(|l| l.starts_with("udp bridge:")).expect("bridge counts");
    assert!(bridge.contains("malformed: 0") && bridge.contains("clients: 1"), "{bridge}");
    let log = std::fs::read_to_string(&forces).expect("forces.csv");
    let rows: Vec<Vec<f64>> =
        log.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().expect("a number")).collect()).collect();
    assert!(rows.len() > 500, "a force per loop tick: {}", rows.len());
    let peak = rows.iter().map(|r| r[5].hypot(r[6]).hypot(r[7])).fold(0.0, f64::max);
    assert!(peak > 1e-3, "the spatula met the tissue: {peak} N");
    assert!(out.join("haptics.csv").exists() && out.join("physics.csv").exists());
}
