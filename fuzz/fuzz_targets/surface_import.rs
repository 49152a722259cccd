//! Every surface importer (chosen by the first byte) never panics, whatever the file holds.
#![no_main]
use std::io::Write;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&kind, body)) = data.split_first() else { return };
    let ext = ["obj", "stl", "ply", "gii", "obj.gz", "stl.gz"][kind as usize % 6];
    let dir = std::env::temp_dir().join(format!("fissure-fuzz-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let path = dir.join(format!("input.{ext}"));
    if let Ok(mut f) = std::fs::File::create(&path) {
        let _ = f.write_all(body);
    }
    let _ = fissure_preprocess::import::read_surface(&path);
});
