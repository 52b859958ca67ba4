//! Writes the fuzz corpus from the paper's suite: the frames of paper60 scenarios as the
//! service receives them, object lists and camera+lidar frames (each lidar batch cut to
//! its first 256 points, so that a seed stays small), as JSON and as protobuf.
//!
//! `cargo run --release --example fuzz_corpus -- fuzz/corpus`

use prost::Message;
use rowguard::eval::ClosedLoop;
use rowguard::eval::suite::{PerceptionPath, SuiteConfig};
use rowguard::service::grpc;
use rowguard::sim::scenario::{self, GeneratorConfig, SuiteSeed};
use std::path::PathBuf;

const POINTS_PER_BATCH: u32 = 256;

fn main() -> std::io::Result<()> {
    let root = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "corpus".into()));
    let (json_dir, proto_dir) = (root.join("frame_json"), root.join("frame_protobuf"));
    std::fs::create_dir_all(&json_dir)?;
    std::fs::create_dir_all(&proto_dir)?;
    let list = scenario::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let mut written = 0;
    for (path, scenarios) in [
        (PerceptionPath::Objects, &list[..30]),
        (PerceptionPath::Sensors, &list[30..36]),
    ] {
        let config = SuiteConfig {
            perception_path: path,
            ..SuiteConfig::default()
        };
        for (k, s) in scenarios.iter().enumerate() {
            for (i, mut frame) in ClosedLoop::oracle_frames(s, &config)
                .into_iter()
                .enumerate()
                .step_by(3)
            {
                for batch in &mut frame.lidar {
                    batch.point_count = batch.point_count.min(POINTS_PER_BATCH);
                    let bytes = (batch.point_count * batch.point_step) as usize;
                    batch.data.truncate(bytes);
                }
                let name = format!("{path:?}-{k:02}-{i:02}").to_lowercase();
                std::fs::write(
                    json_dir.join(format!("{name}.json")),
                    serde_json::to_vec(&frame).expect("a frame serialises"),
                )?;
                std::fs::write(
                    proto_dir.join(format!("{name}.pb")),
                    grpc::frame_to(&frame).encode_to_vec(),
                )?;
                written += 1;
            }
        }
    }
    println!(
        "{written} seeds in each of {} and {}",
        json_dir.display(),
        proto_dir.display()
    );
    Ok(())
}
