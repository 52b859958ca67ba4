//! Any bytes as a REST frame body: JSON decoding as the REST layer does it, then the
//! service path.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rowguard::sensors::Frame;

fuzz_target!(|data: &[u8]| {
    if let Ok(frame) = serde_json::from_slice::<Frame>(data) {
        rowguard_fuzz::ingest(frame);
    }
});
