//! Decompression bombs: a `.gz` surface whose stream decompresses to far more than its format
//! needs. Where the header declares counts (binary STL, PLY) the cap is a multiple of what they
//! need, so the bomb is refused after a few megabytes instead of gigabytes; where it declares
//! none (OBJ), the global cap applies, which `FISSURE_MAX_DECOMPRESSED_BYTES` sets. This file is
//! its own test process because it sets that variable.

mod common;

use std::io::Write as _;
use std::time::Instant;

use common::*;
use fissure_preprocess::import::{DECLARED_MULTIPLE, DECLARED_SLACK_BYTES, read_surface};

/// `bytes` then `zeros` zero bytes, gzipped (zeros compress about 1000:1).
fn gzip_padded(bytes: &[u8], zeros: usize) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).expect("gzip");
    let block = vec![0u8; 1 << 20];
    let mut left = zeros;
    while left > 0 {
        let n = left.min(block.len());
        e.write_all(&block[..n]).expect("gzip");
        left -= n;
    }
    e.finish().expect("gzip")
}

#[test]
fn bombs_are_refused_at_a_multiple_of_their_declared_size() {
    let dir = tempfile::tempdir().expect("dir");
    let stl = stl_binary(&box_triangles(), &BOX_VERTICES);
    let ply = ply_binary(None);
    // An honest file still reads.
    let ok = write(dir.path(), "box.stl.gz", &gzip_padded(&stl, 0));
    assert_eq!(read_surface(&ok).expect("reads").triangles.len(), 12);
    for (name, data) in [("bomb.stl.gz", &stl), ("bomb.ply.gz", &ply)] {
        // 256 MiB of zeros after a 12-triangle box: a few hundred KiB compressed.
        let bomb = gzip_padded(data, 256 << 20);
        assert!(bomb.len() < 2 << 20, "{}", bomb.len());
        let path = write(dir.path(), name, &bomb);
        let t = Instant::now();
        let err = read_surface(&path).expect_err("refused").to_string();
        let ms = t.elapsed().as_secs_f64() * 1e3;
        println!("{name} ({} bytes): {err} ({ms:.0} ms)", bomb.len());
        assert!(err.contains(name) && err.contains("the counts in its header need"), "{err}");
        // The header's counts are exactly the file's (the STL) or a lower bound (the PLY, its lists
        // taken at three items): the cap is at most the multiple of the real size.
        let cap = (data.len() as u64) * DECLARED_MULTIPLE + DECLARED_SLACK_BYTES;
        let said: u64 = err
            .split("more than ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .expect("a cap");
        assert!(said <= cap, "cap {said} over {cap}");
    }
    // A format without counts (OBJ) is held to the global cap, which the environment sets (one
    // test function, so that no other thread reads the environment meanwhile).
    // The OBJ box followed by 64 MiB of zeros, under a cap of 16 MiB.
    let bomb = gzip_padded(obj_text().as_bytes(), 64 << 20);
    let path = write(dir.path(), "bomb.obj.gz", &bomb);
    // SAFETY: the only test in this process that reads or writes the environment.
    unsafe { std::env::set_var("FISSURE_MAX_DECOMPRESSED_BYTES", (16u64 << 20).to_string()) };
    let err = read_surface(&path).expect_err("refused").to_string();
    unsafe { std::env::remove_var("FISSURE_MAX_DECOMPRESSED_BYTES") };
    println!("{err}");
    assert!(err.contains("more than 16777216 bytes") && err.contains("FISSURE_MAX_DECOMPRESSED_BYTES"), "{err}");
}
