//! The TetGen and Gmsh importers never panic, whatever the files hold.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&kind, body)) = data.split_first() else { return };
    let dir = std::env::temp_dir().join(format!("fissure-fuzz-vol-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    if kind % 2 == 0 {
        let path = dir.join("input.msh");
        let _ = std::fs::write(&path, body);
        let _ = fissure_preprocess::import::read_volume(&path);
    } else {
        // Split at the first zero byte into the .node and .ele files.
        let cut = body.iter().position(|&b| b == 0).unwrap_or(body.len());
        let _ = std::fs::write(dir.join("input.node"), &body[..cut]);
        let _ = std::fs::write(dir.join("input.ele"), body.get(cut + 1..).unwrap_or(&[]));
        let _ = fissure_preprocess::import::read_volume(&dir.join("input.node"));
    }
});
