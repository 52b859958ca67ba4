//! Road users as real stacks report them, over both transports: every class with its body
//! (centre, length, width) and an existence probability, the ego's body and reference
//! point given once per session; unknown JSON fields and bad bodies refused by name.

use super::common::{self, frame};
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use serde_json::{Value, json};

/// A REST frame at `t` with the ego on the south approach and `objects`.
fn rest_frame(t: f64, objects: Value) -> Value {
    json!({"timestamp_s": t, "ego": {"x": 1.75, "y": -(30.0 - 2.0 * t), "speed": 4.0,
           "heading": std::f64::consts::FRAC_PI_2},
           "objects": {"objects": objects}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_class_and_body_is_accepted_and_bad_ones_are_named() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    // The ego as Autoware reports it: base_link on the rear axle.
    let mut create = serde_json::to_value(common::create(PlannerKind::Fsm)).unwrap();
    create["context"]["ego_vehicle"] =
        json!({"length": 4.9, "width": 1.9, "reference": "rear_axle", "rear_overhang": 1.1});
    let r = http
        .post(format!("{base}/v1/sessions"))
        .json(&create)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let info: Value = r.json().await.unwrap();
    assert_eq!(info["context"]["ego_vehicle"]["reference"], "rear_axle");
    let id = info["session_id"].as_str().unwrap();
    let url = format!("{base}/v1/sessions/{id}/frames");
    let everyone = json!([
        {"id": 1, "class": "car", "x": 25.0, "y": 1.75, "vx": -4.0, "length": 4.6, "width": 1.8},
        {"id": 2, "class": "truck", "x": -1.75, "y": 30.0, "vy": -3.0, "length": 12.0},
        {"id": 3, "class": "bus", "x": -30.0, "y": -1.75, "vx": 3.0},
        {"id": 4, "class": "motorcycle", "x": 40.0, "y": 1.75, "vx": -6.0,
         "existence_probability": 0.4},
        {"id": 5, "class": "bicycle", "x": -8.0, "y": -5.0},
        {"id": 6, "class": "pedestrian", "x": 8.0, "y": 5.0},
        {"id": 7, "class": "unknown", "x": 60.0, "y": 1.75},
        {"id": 8, "class": "vehicle", "x": 70.0, "y": 1.75},
        {"id": 9, "class": "cyclist", "x": 8.0, "y": -5.0}
    ]);
    let r = http
        .post(&url)
        .json(&rest_frame(1.0, everyone))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let refused = [
        (
            "unknown field",
            json!([{"id": 1, "class": "car", "x": 25.0, "y": 1.75, "lenght": 4.6}]),
            "lenght",
        ),
        (
            "unknown class",
            json!([{"id": 1, "class": "tram", "x": 25.0, "y": 1.75}]),
            "tram",
        ),
        (
            "zero length",
            json!([{"id": 1, "class": "car", "x": 25.0, "y": 1.75, "length": 0.0}]),
            "objects.objects[0].length",
        ),
        (
            "absurd width",
            json!([{"id": 1, "class": "bus", "x": 25.0, "y": 1.75, "width": 40.0}]),
            "objects.objects[0].width",
        ),
        (
            "existence above one",
            json!([{"id": 1, "class": "car", "x": 25.0, "y": 1.75, "existence_probability": 1.5}]),
            "existence_probability",
        ),
    ];
    for (k, (name, objects, text)) in refused.into_iter().enumerate() {
        let r = http
            .post(&url)
            .json(&rest_frame(2.0 + k as f64, objects))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 400, "{name}");
        let err: Value = r.json().await.unwrap();
        let message = err["error"]["message"].as_str().unwrap_or_default();
        assert!(message.contains(text), "{name}: {message}");
    }
    // An unknown field anywhere else, and a bad ego body at creation.
    let mut stray = rest_frame(9.0, json!([]));
    stray["ego"]["yaw_rate_typo"] = json!(0.1);
    let r = http.post(&url).json(&stray).send().await.unwrap();
    assert_eq!(r.status(), 400);
    let message: Value = r.json().await.unwrap();
    assert!(
        message["error"]["message"]
            .as_str()
            .unwrap()
            .contains("yaw_rate_typo")
    );
    for (body, field) in [
        (json!({"length": 0.2}), "context.ego_vehicle.length"),
        (
            json!({"length": 4.5, "rear_overhang": 6.0}),
            "context.ego_vehicle.rear_overhang",
        ),
        (json!({"length": 4.5, "wheelbase": 2.7}), "wheelbase"),
    ] {
        let mut bad = create.clone();
        bad["context"]["ego_vehicle"] = body;
        let r = http
            .post(format!("{base}/v1/sessions"))
            .json(&bad)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 400, "{field}");
        let err: Value = r.json().await.unwrap();
        let message = err["error"]["message"].as_str().unwrap_or_default();
        assert!(message.contains(field), "{field}: {message}");
    }

    // The same over gRPC: every class decided, a bad length named.
    let mut c = common::grpc(&server).await;
    let mut request = rowguard::service::grpc::create_session_to(&common::create(PlannerKind::Fsm));
    request.context.as_mut().unwrap().ego_vehicle = Some(pb::EgoVehicle {
        length: 4.9,
        width: 1.9,
        reference: pb::EgoReference::RearAxle as i32,
        rear_overhang: 1.1,
    });
    let id = common::open_with(&mut c, request).await;
    let mut f = frame(1.0);
    let objects = &mut f.objects.as_mut().unwrap().objects;
    let template = objects[0].clone();
    for (k, class) in [
        pb::ObjectClass::Truck,
        pb::ObjectClass::Bus,
        pb::ObjectClass::Motorcycle,
        pb::ObjectClass::Unknown,
    ]
    .into_iter()
    .enumerate()
    {
        objects.push(pb::TrackedObject {
            id: 20 + k as u64,
            object_class: class as i32,
            x: 40.0 + 15.0 * k as f64,
            length: Some(8.0),
            existence_probability: Some(0.9),
            ..template.clone()
        });
    }
    let d = common::decide(&mut c, &id, f).await.unwrap();
    assert_eq!(d.frame_index, 0);
    let mut bad = frame(2.0);
    bad.objects.as_mut().unwrap().objects[0].length = Some(-4.5);
    let e = common::decide(&mut c, &id, bad).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().contains("objects.objects[0].length"),
        "{}",
        e.message()
    );
    server.shutdown().await;
}
