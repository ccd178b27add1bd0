//! The weight loader on arbitrary bytes: it must return Ok or Err, never panic, hang or
//! allocate without bound. Seed the corpus with the tiny fixture (see fuzz/README.md).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = bayesdepth::Model::from_bytes(data, std::path::Path::new("fuzz.safetensors"));
});
