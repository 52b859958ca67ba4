//! `rowguard-load` against a local server gives the quality metrics `rowguard suite
//! --perception objects` gives for the same seed and planners (timing fields exempt).

use rowguard::eval::suite::{self, Column, PerceptionPath, SuiteConfig};
use rowguard::eval::{PlannerMetrics, report};
use rowguard::pipeline::PlannerKind;
use rowguard::service::{self, CoreConfig, ServeConfig};
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, SuiteSeed};
use rowguard_load::{LoadConfig, Transport, run};

/// The quality fields, timing ones left out.
fn quality(m: &PlannerMetrics) -> serde_json::Value {
    let mut v = serde_json::to_value(m).unwrap();
    let o = v.as_object_mut().unwrap();
    for timing in [
        "processing_time_s",
        "p99_processing_time_s",
        "real_time_fraction",
        "belief_update_s",
    ] {
        assert!(o.remove(timing).is_some(), "{timing} is a field");
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_load_client_scores_as_the_suite_does() {
    let _alone = crate::ALONE.read().await;
    let n = 60;
    let planners = PlannerKind::ALL.to_vec();
    let columns: Vec<Column> = planners.iter().map(|&k| k.into()).collect();
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let list = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, n);
    let local = suite::run_suite("paper60", list, &columns, &config, 2, &|| {}).unwrap();
    let expected = report::summarise(&local);

    let mut serve = ServeConfig {
        grpc_addr: "127.0.0.1:0".into(),
        http_addr: "127.0.0.1:0".into(),
        core: CoreConfig::default(),
        ..ServeConfig::default()
    };
    // Warmed up, as a deployed server is before it reports ready: the comparison is of
    // decisions, and a cold server's first QMDP sessions wait seconds for their solve.
    serve.core.warm_up = true;
    let server = service::start(serve).await.unwrap();
    while !server.core.is_warm() {
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    for (transport, target) in [
        (Transport::Grpc, format!("http://{}", server.grpc_addr)),
        (Transport::Rest, format!("http://{}", server.http_addr)),
    ] {
        let got = run(LoadConfig {
            scenarios: n,
            planners: planners.clone(),
            concurrency: 8,
            deadline_ms: Some(1_000.0),
            ..LoadConfig::new(target, transport)
        })
        .await
        .unwrap();
        assert!(got.errors.is_empty(), "{:?}", got.errors);
        assert_eq!(got.sessions, (n * planners.len()) as u64);
        assert_eq!(got.deadline_misses, 0);
        for p in &planners {
            let name = p.name();
            let (want, have) = (&expected.planners[name], &got.quality.planners[name]);
            assert_eq!(
                quality(&have.all),
                quality(&want.all),
                "{transport:?} {name}"
            );
            assert_eq!(quality(&have.adversarial), quality(&want.adversarial));
            assert_eq!(quality(&have.normal), quality(&want.normal));
        }
        assert_eq!(
            serde_json::to_value(&got.quality.per_scenario).unwrap(),
            serde_json::to_value(&expected.per_scenario).unwrap(),
            "{transport:?}"
        );
    }
    server.shutdown().await;
}

/// `--frame-rate 10`: the sessions send ten frames a second of scenario time, and score as
/// `rowguard suite --frame-rate 10` does; a rate the suite has no step for is refused.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn at_ten_frames_a_second_the_load_client_scores_as_the_suite_does() {
    let _alone = crate::ALONE.read().await;
    // The FSM: no planner solve to wait for on a cold server.
    let n = 10;
    let planners = vec![PlannerKind::Fsm];
    let columns: Vec<Column> = planners.iter().map(|&k| k.into()).collect();
    let mut config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    config.sim.decision_interval = 0.1;
    let list = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, n);
    let local = suite::run_suite("paper60", list, &columns, &config, 2, &|| {}).unwrap();
    let expected = report::summarise(&local);
    let server = service::start(ServeConfig {
        grpc_addr: "127.0.0.1:0".into(),
        http_addr: "127.0.0.1:0".into(),
        // Unpaced 10 Hz sessions pass the default 200 frames a second per session; no
        // warm-up (its QMDP solves would hold the planning threads the FSM needs).
        core: CoreConfig {
            frame_rate_hz: 0.0,
            warm_up: false,
            ..CoreConfig::default()
        },
        ..ServeConfig::default()
    })
    .await
    .unwrap();
    let target = format!("http://{}", server.grpc_addr);
    let at = |frame_rate| LoadConfig {
        scenarios: n,
        planners: planners.clone(),
        concurrency: 4,
        deadline_ms: Some(1_000.0),
        frame_rate,
        ..LoadConfig::new(target.clone(), Transport::Grpc)
    };
    let got = run(at(10)).await.unwrap();
    assert!(got.errors.is_empty(), "{:?}", got.errors);
    assert_eq!(got.deadline_misses, 0);
    let frames: usize = local.records.iter().map(|r| r.steps.len()).sum();
    assert_eq!(got.decisions as usize, frames);
    let once = run(at(1)).await.unwrap();
    assert!(
        got.decisions > 5 * once.decisions,
        "{} frames at 10 Hz, {} at 1 Hz",
        got.decisions,
        once.decisions
    );
    for p in &planners {
        let name = p.name();
        assert_eq!(
            quality(&got.quality.planners[name].all),
            quality(&expected.planners[name].all),
            "{name}"
        );
    }
    let refused = run(at(3)).await.unwrap_err();
    assert!(
        refused.to_string().contains("allows 1, 2, 5 or 10"),
        "{refused}"
    );
    server.shutdown().await;
}
