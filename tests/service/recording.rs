//! Live sessions recorded to MCAP over both transports replay bit for bit in-process, and
//! a session that asks to be recorded on a server without a directory is refused.

use super::common;
use rowguard::eval::suite::{PerceptionPath, SuiteConfig};
use rowguard::eval::{ClosedLoop, DecisionRecord};
use rowguard::pipeline::PlannerKind;
use rowguard::service::grpc::{action_from, create_session_to, frame_to};
use rowguard::service::proto as pb;
use rowguard::service::recording::{Recording, replay};
use rowguard::service::{CoreConfig, CreateSession, DecisionOut, RunningServer};
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, Scenario, SuiteSeed};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

/// A fresh directory under the system's temporary one.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rowguard-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn request(scenario: &Scenario, planner: PlannerKind) -> CreateSession {
    let mut r = ClosedLoop::session_request(scenario, planner);
    r.settings.record = true;
    // A generous deadline: a cut search could not be replayed bit for bit.
    r.settings.deadline_ms = Some(1_000.0);
    r
}

/// Drives `scenario` in closed loop over a gRPC `Drive` stream; returns the session's id
/// and the number of frames sent.
async fn over_grpc(
    server: &RunningServer,
    scenario: &Scenario,
    planner: PlannerKind,
    config: &SuiteConfig,
) -> (String, usize) {
    let mut c = common::grpc(server).await;
    let id = common::open_with(&mut c, create_session_to(&request(scenario, planner))).await;
    let (tx, rx) = mpsc::channel(1);
    let mut replies = c.drive(ReceiverStream::new(rx)).await.unwrap().into_inner();
    let mut world = ClosedLoop::new(scenario, config);
    let mut sent = 0;
    while world.next_decision() {
        tx.send(pb::DriveRequest {
            session_id: id.clone(),
            frame: Some(frame_to(&world.frame())),
        })
        .await
        .unwrap();
        sent += 1;
        let d = replies.message().await.unwrap().unwrap().decision.unwrap();
        world.apply(
            DecisionRecord::acted(action_from(d.action).unwrap()),
            &|_| None,
        );
    }
    drop(tx);
    assert!(replies.message().await.unwrap().is_none());
    c.close_session(pb::CloseSessionRequest {
        session_id: id.clone(),
    })
    .await
    .unwrap();
    (id, sent)
}

/// The same over REST, with one frame sent twice (a retry, answered as it was).
async fn over_rest(
    server: &RunningServer,
    scenario: &Scenario,
    planner: PlannerKind,
    config: &SuiteConfig,
) -> (String, usize) {
    let base = common::rest(server);
    let http = reqwest::Client::new();
    let id = common::open_rest_as(&http, &base, None, &request(scenario, planner)).await;
    let mut world = ClosedLoop::new(scenario, config);
    let mut sent = 0;
    while world.next_decision() {
        let frame = world.frame();
        let url = format!("{base}/v1/sessions/{id}/frames");
        let d: DecisionOut = common::post_json(&http, &url, &frame).await;
        if sent == 1 {
            let again: DecisionOut = common::post_json(&http, &url, &frame).await;
            assert_eq!(again.frame_index, d.frame_index);
        }
        sent += 1;
        world.apply(DecisionRecord::acted(d.action), &|_| None);
    }
    let closed = http
        .delete(format!("{base}/v1/sessions/{id}"))
        .send()
        .await
        .unwrap();
    assert!(closed.status().is_success());
    (id, sent)
}

/// A server recording to a fresh directory `name`, flushing every 50 ms.
async fn recording_server(name: &str) -> (RunningServer, PathBuf) {
    let dir = scratch_dir(name);
    let mut core = CoreConfig::default();
    core.recording.dir = Some(dir.clone());
    core.recording.flush_interval_s = 0.05;
    (common::start(core).await, dir)
}

/// The finished recording of session `id` in `dir`, waiting for the writer to end it.
///
/// It is read from its part 0 (`<base>.mcap`, the shortest of its files' names; part k is
/// `<base>.k.mcap`): a session whose file grew past the size cap at a flush has several
/// parts, the directory lists them in no set order, and read from part k a recording holds
/// only the frames from there on.
pub fn finished_recording(dir: &Path, id: &str) -> Recording {
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        let file = std::fs::read_dir(dir)
            .unwrap()
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with(id))
            })
            .min_by_key(|p| p.as_os_str().len());
        if let Some(file) = file
            && let Ok(r) = Recording::read(&file)
            && r.truncated.is_empty()
        {
            return r;
        }
        assert!(
            Instant::now() < until,
            "the recording of {id} was not finished"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn recorded_sessions_replay_bit_for_bit_over_both_transports() {
    let (server, dir) = recording_server("recording").await;
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let objects = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    // Camera boxes and lidar batches too, so that every part of a frame goes through the
    // recording.
    let sensors = SuiteConfig::default();
    let mut replayed = 0;
    for (i, planner) in PlannerKind::ALL.into_iter().enumerate() {
        let scenario = &all[[0, 25, 40, 59][i]];
        for transport in ["grpc", "rest"] {
            let config = if transport == "grpc" && planner == PlannerKind::Qmdp {
                &sensors
            } else {
                &objects
            };
            let (id, sent) = match transport {
                "grpc" => over_grpc(&server, scenario, planner, config).await,
                _ => over_rest(&server, scenario, planner, config).await,
            };
            let recording = finished_recording(&dir, &id);
            assert_eq!(recording.frames.len(), sent, "{planner:?} over {transport}");
            assert_eq!(recording.dropped, 0);
            let header = recording.header();
            assert_eq!(
                (header.planner, header.session_id.as_str()),
                (planner, id.as_str())
            );
            let report = replay(&recording, None).unwrap();
            assert!(
                report.reproduced(),
                "{planner:?} over {transport}: {:?}",
                report.first_difference
            );
            assert_eq!(report.identical, sent);
            if transport == "rest" {
                // The retry's answer is recorded beside the first, and the event says so.
                assert_eq!(recording.decisions.len(), sent + 1);
                assert!(
                    recording
                        .events
                        .iter()
                        .any(|e| matches!(e, rowguard::service::recording::Event::Retried { .. }))
                );
            }
            replayed += 1;
        }
    }
    assert_eq!(replayed, 8);
    server.shutdown().await;
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_planner_replays_the_same_frames_and_names_where_it_disagrees() {
    let (server, dir) = recording_server("recording-other").await;
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let (id, sent) = over_grpc(&server, &all[3], PlannerKind::Qmdp, &config).await;
    let recording = finished_recording(&dir, &id);
    let report = replay(&recording, Some(PlannerKind::Fsm)).unwrap();
    assert_eq!((report.frames, report.compared), (sent, sent));
    assert!(!report.reproduced(), "another planner is no audit");
    assert_eq!(report.same_action + report.disagreements.len(), sent);
    for d in &report.disagreements {
        assert_ne!(d.recorded_action, Some(d.replayed_action));
    }
    // The audit notices a recording that is not what the session ran: another seed (the
    // belief's particles differ), or one frame moved.
    assert!(replay(&recording, None).unwrap().reproduced());
    let mut reseeded = recording.clone();
    reseeded.header.as_mut().unwrap().settings.seed ^= 1;
    let report = replay(&reseeded, None).unwrap();
    assert!(!report.reproduced() && report.first_difference.is_some());
    let mut moved = recording.clone();
    let (&index, frame) = moved.frames.iter_mut().nth(1).unwrap();
    frame.ego.y -= 40.0;
    let report = replay(&moved, None).unwrap();
    let first = report.first_difference.expect("a difference");
    assert!(first.frame_index >= index, "{first:?}");
    server.shutdown().await;
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_recording_carries_a_foxglove_scene_that_draws_to_png() {
    use foxglove::messages::SceneUpdate;
    let (server, dir) = recording_server("recording-scene").await;
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let (id, sent) = over_grpc(&server, &all[3], PlannerKind::Fsm, &config).await;
    server.shutdown().await;
    let recording = finished_recording(&dir, &id);
    // One scene per answer, in the junction frame; the junction comes with the first.
    assert_eq!(recording.scenes.len(), recording.decisions.len());
    let entity = |u: &SceneUpdate, id: &str| u.entities.iter().find(|e| e.id == id).cloned();
    let first = &recording.scenes[0].1;
    let junction = entity(first, "junction").expect("the junction in the first scene");
    assert!(
        junction.lines.len() >= 4 * 5,
        "{} lines",
        junction.lines.len()
    );
    assert!(
        recording.scenes[1..]
            .iter()
            .all(|(_, u)| entity(u, "junction").is_none())
    );
    let mut labelled = 0;
    for (index, update) in &recording.scenes {
        // A retry repeats its frame's answer: any answer to the frame.
        let decision = recording
            .decisions
            .iter()
            .find(|d| d.frame_index == *index)
            .expect("the scene's answer");
        let said = entity(update, "decision").expect("the decision");
        let action = pb::Action::try_from(decision.action).unwrap().as_str_name();
        // What decided it, as the explanation says it (the reason ends with the same).
        let why = &decision.explanation.as_ref().expect("explained").text;
        assert!(!why.is_empty() && decision.reason.ends_with(why.as_str()));
        assert!(said.texts[0].text.ends_with(why.as_str()), "{index}");
        assert!(
            said.texts[0]
                .text
                .starts_with(action.trim_start_matches("ACTION_"))
        );
        let frame = &recording.frames[index];
        let users = entity(update, "road_users").expect("the road users");
        let listed = frame.objects.as_ref().map_or(0, |l| l.objects.len());
        assert_eq!((users.cubes.len(), users.texts.len()), (listed, listed));
        // Each box is labelled with the caller's track id.
        for (o, t) in frame
            .objects
            .iter()
            .flat_map(|l| &l.objects)
            .zip(&users.texts)
        {
            assert!(t.text.starts_with(&o.id.to_string()), "{}", t.text);
            labelled += 1;
        }
    }
    assert!(labelled > 0, "the scenario shows road users");
    // The scene draws to PNG: every frame, or the ones chosen.
    let pictures = dir.join("png");
    std::fs::create_dir_all(&pictures).unwrap();
    let chosen = [0, sent as u64 / 2, sent as u64 - 1];
    let written = rowguard::service::recording::draw_frames(&recording, &chosen, &pictures);
    match written {
        Ok(files) => {
            assert_eq!(files.len(), 3);
            for f in &files {
                let bytes = std::fs::read(f).unwrap();
                assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", f.display());
                assert!(
                    bytes.len() > 10_000,
                    "{}: {} bytes",
                    f.display(),
                    bytes.len()
                );
            }
        }
        // Only a machine without a TrueType font (`.ci/run` installs DejaVu) may fail,
        // for want of labels; nothing else may.
        Err(rowguard::service::recording::PictureError::NoFont(why)) => {
            let dejavu = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
            assert!(
                !std::path::Path::new(dejavu).exists(),
                "{dejavu} is there: {why}"
            );
            eprintln!("{why}");
        }
        Err(e) => panic!("{e}"),
    }
    let missing = rowguard::service::recording::draw_frames(&recording, &[9_999], &pictures);
    assert!(missing.unwrap_err().to_string().contains("9999"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test]
async fn recording_without_a_directory_is_refused_naming_the_setting() {
    let server = common::start(CoreConfig::default()).await;
    let mut c = common::grpc(&server).await;
    let mut request = common::create(PlannerKind::Fsm);
    request.settings.record = true;
    let status = c
        .create_session(create_session_to(&request))
        .await
        .unwrap_err();
    assert_eq!(status.code(), tonic::Code::InvalidArgument);
    assert!(
        status.message().contains("settings.record"),
        "{}",
        status.message()
    );
    let http = reqwest::Client::new();
    let response = http
        .post(format!("{}/v1/sessions", common::rest(&server)))
        .json(&request)
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 400);
    let body = response.text().await.unwrap();
    assert!(body.contains("settings.record"), "{body}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_server_leaves_every_flushed_chunk_readable_and_replayable() {
    let dir = scratch_dir("recording-kill");
    let config = dir.join("rowguard.toml");
    std::fs::write(&config, "[core.recording]\nflush_interval_s = 0.05\n").unwrap();
    let recordings = dir.join("recordings");
    let mut args = common::FREE_PORTS.to_vec();
    let (config_arg, dir_arg) = (
        config.to_string_lossy().into_owned(),
        recordings.to_string_lossy().into_owned(),
    );
    args.extend(["--config", &config_arg, "--record-dir", &dir_arg]);
    let mut spawned = common::spawn_binary(&args, &[]);
    let base = format!("http://{}", spawned.http);
    let http = reqwest::Client::new();
    let all = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let scenario = &all[40];
    let id =
        common::open_rest_as(&http, &base, None, &request(scenario, PlannerKind::Despot)).await;
    let mut world = ClosedLoop::new(scenario, &config);
    let mut answered = Vec::new();
    while world.next_decision() {
        let d: DecisionOut = common::post_json(
            &http,
            format!("{base}/v1/sessions/{id}/frames"),
            &world.frame(),
        )
        .await;
        world.apply(DecisionRecord::acted(d.action), &|_| None);
        answered.push(d);
    }
    // Several flushes pass with the session open; then the process dies without a word.
    tokio::time::sleep(Duration::from_millis(400)).await;
    spawned.child.kill().unwrap();
    spawned.child.wait().unwrap();
    let file = std::fs::read_dir(&recordings)
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .expect("a recording");
    let recording = Recording::read(&file).unwrap();
    assert_eq!(
        recording.truncated,
        vec![file.clone()],
        "no summary: it was killed"
    );
    assert_eq!(
        recording.frames.len(),
        answered.len(),
        "every flushed frame reads back"
    );
    assert_eq!(recording.decisions.len(), answered.len());
    let report = replay(&recording, None).unwrap();
    assert!(report.reproduced(), "{:?}", report.first_difference);
    // The command line says the same, and writes its report.
    let json = dir.join("replay.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args([
            "replay",
            &file.to_string_lossy(),
            "--json",
            &json.to_string_lossy(),
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("reproduced"), "{text}");
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(written["identical"], answered.len());
    let _ = std::fs::remove_dir_all(&dir);
}
