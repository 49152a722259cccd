//! The package reader never panics, whatever the bytes.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = fissure::package::from_bytes(data, "fuzz.fsp");
});
