//! Any bytes as a gRPC `Frame`: protobuf decoding, the wire translation, then the
//! service path.
#![no_main]

use libfuzzer_sys::fuzz_target;
use prost::Message;
use rowguard::service::{grpc, proto};

fuzz_target!(|data: &[u8]| {
    let Ok(message) = proto::Frame::decode(data) else {
        return;
    };
    // Decoded messages the wire translation refuses (unknown enums, a missing ego) stop
    // here, as they do in the gRPC layer.
    match grpc::frame_from(message) {
        Ok(frame) => rowguard_fuzz::ingest(frame),
        Err(status) => assert_eq!(status.code(), tonic::Code::InvalidArgument),
    }
});
