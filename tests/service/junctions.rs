//! A session describes its junction, over both transports: a T junction with a priority
//! road, a skewed arm, left-hand traffic and a map frame each change what the same
//! decision sees, and a description that cannot be right is refused, naming the field.

use super::common;
use rowguard::intersection::{Approach, JunctionSpec, Layout};
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use serde_json::{Value, json};
use std::f64::consts::{FRAC_PI_2, PI};

/// Posts `create` as a new session over REST.
async fn post_session(http: &reqwest::Client, base: &str, create: &Value) -> reqwest::Response {
    http.post(format!("{base}/v1/sessions"))
        .json(create)
        .send()
        .await
        .unwrap()
}

/// The FSM's actions over REST for a session of `context` (merged over the common
/// all-way-stop context), one per frame of `frames`.
async fn actions(base: &str, context: Value, frames: &[Value]) -> Vec<String> {
    let http = reqwest::Client::new();
    let mut create = serde_json::to_value(common::create(PlannerKind::Fsm)).unwrap();
    for (k, v) in context.as_object().unwrap() {
        create["context"][k] = v.clone();
    }
    let r = post_session(&http, base, &create).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let info: Value = r.json().await.unwrap();
    if let Some(junction) = context.get("junction") {
        assert_eq!(
            &info["context"]["junction"], junction,
            "the junction is echoed"
        );
    }
    let url = format!(
        "{base}/v1/sessions/{}/frames",
        info["session_id"].as_str().unwrap()
    );
    let mut out = Vec::new();
    for f in frames {
        let d: Value = common::post_json(&http, &url, f).await;
        out.push(d["action"].as_str().expect("an action").to_string());
    }
    out
}

/// One frame at `t` with the ego stopped at `ego` and `objects`.
fn frame(t: f64, ego: (f64, f64, f64), objects: Value) -> Value {
    json!({"timestamp_s": t,
           "ego": {"x": ego.0, "y": ego.1, "speed": 0.0, "heading": ego.2},
           "objects": {"objects": objects}})
}

/// A car `ahead` metres before its line on `approach`'s inbound lane of `layout`, its
/// front towards the box, coming at `speed`, at time `t`.
fn car_on(layout: &Layout, approach: Approach, ahead: f64, speed: f64, t: f64) -> Value {
    let arm = layout.arm(approach);
    let along = arm.stop_line + ahead - speed * t + 2.25;
    let (x, y) = arm.point(along, arm.inbound_lane(0));
    let heading = (-arm.out.1).atan2(-arm.out.0);
    json!({"id": 7, "class": "car", "x": x, "y": y, "heading": heading,
           "vx": -arm.out.0 * speed, "vy": -arm.out.1 * speed})
}

/// The ego stopped with its front 0.5 m before `approach`'s line in `layout`.
fn ego_at_line(layout: &Layout, approach: Approach) -> (f64, f64, f64) {
    let arm = layout.arm(approach);
    let (x, y) = arm.point(arm.stop_line + 0.5 + 2.25, arm.inbound_lane(0));
    (x, y, (-arm.out.1).atan2(-arm.out.0))
}

fn layout_of(junction: &Value) -> Layout {
    Layout::new(&serde_json::from_value::<JunctionSpec>(junction.clone()).unwrap()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_t_junction_with_a_priority_road_over_rest() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    // North–south is the through road; the east arm is the stem, with a stop sign.
    let tee = json!({"arms": [{"approach": "north"}, {"approach": "east", "control": "stop"},
                              {"approach": "south"}]});
    let layout = layout_of(&tee);
    let ego = ego_at_line(&layout, Approach::East);
    assert!((ego.0 - 10.25).abs() < 1e-9 && (ego.1 - 1.75).abs() < 1e-9);
    let context = json!({"control": "priority_north_south", "ego_approach": "east",
                         "ego_route": "left", "junction": tee});
    // A car on the through road from the north, 20 m out at 8 m/s: the stem waits.
    let coming: Vec<Value> = (0..3)
        .map(|t| {
            let t = t as f64;
            frame(
                t,
                ego,
                json!([car_on(&layout, Approach::North, 20.0, 8.0, t)]),
            )
        })
        .collect();
    let got = actions(&base, context.clone(), &coming).await;
    assert!(got.iter().all(|a| a != "GO"), "{got:?}");
    // Nobody on the through road: having stopped, the stem goes.
    let empty: Vec<Value> = (0..3).map(|t| frame(t as f64, ego, json!([]))).collect();
    let got = actions(&base, context.clone(), &empty).await;
    assert_eq!(got.last().map(String::as_str), Some("GO"), "{got:?}");
    // A route into the missing west arm, or an ego on it, is refused by name.
    let http = reqwest::Client::new();
    for (field, value, needle) in [
        ("ego_route", "straight", "context.ego_route"),
        ("ego_approach", "west", "context.ego_approach"),
    ] {
        let mut create = serde_json::to_value(common::create(PlannerKind::Fsm)).unwrap();
        create["context"] = context.clone();
        create["context"][field] = json!(value);
        let r = post_session(&http, &base, &create).await;
        assert_eq!(r.status(), 400);
        let text = r.text().await.unwrap();
        assert!(text.contains(needle), "{text}");
    }
    server.shutdown().await;
}

/// A 4-arm junction whose east arm points 30° north of east.
fn skewed() -> Value {
    json!({"arms": [{"approach": "north"}, {"approach": "east", "heading_deg": 30.0},
                    {"approach": "south"}, {"approach": "west"}]})
}

fn skewed_frames(layout: &Layout) -> Vec<Value> {
    let ego = ego_at_line(layout, Approach::South);
    (0..4)
        .map(|t| {
            let t = t as f64;
            frame(
                t,
                ego,
                json!([car_on(layout, Approach::East, 20.0, 5.0, t)]),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_skewed_arm_is_read_where_it_really_is() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let layout = layout_of(&skewed());
    assert!(
        layout.arm(Approach::East).stop_line > 9.0,
        "the mouth moves out"
    );
    let frames = skewed_frames(&layout);
    // Right before left: the car on the skewed east arm is on the ego's right.
    let context = json!({"control": "right_before_left", "ego_approach": "south",
                         "ego_route": "straight", "junction": skewed()});
    let got = actions(&base, context, &frames).await;
    assert!(got.iter().all(|a| a == "YIELD"), "{got:?}");
    // The built-in junction has no road there: the same car is off the map.
    let context = json!({"control": "right_before_left", "ego_approach": "south",
                         "ego_route": "straight"});
    let got = actions(&base, context, &frames).await;
    assert!(got.iter().all(|a| a == "GO"), "{got:?}");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_map_frame_gives_the_same_decisions_as_the_junction_frame() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let layout = layout_of(&skewed());
    let frames = skewed_frames(&layout);
    // The junction's centre at UTM-like coordinates, its x axis 37° from the map's.
    let (x0, y0, yaw) = (651_234.5, 5_412_345.25, 37.0f64);
    let (s, c) = yaw.to_radians().sin_cos();
    let to_map = |p: (f64, f64)| (x0 + c * p.0 - s * p.1, y0 + s * p.0 + c * p.1);
    let mapped: Vec<Value> = frames
        .iter()
        .map(|f| {
            let mut f = f.clone();
            let (x, y) = to_map((
                f["ego"]["x"].as_f64().unwrap(),
                f["ego"]["y"].as_f64().unwrap(),
            ));
            f["ego"]["x"] = json!(x);
            f["ego"]["y"] = json!(y);
            f["ego"]["heading"] = json!(f["ego"]["heading"].as_f64().unwrap() + yaw.to_radians());
            for o in f["objects"]["objects"].as_array_mut().unwrap() {
                let (x, y) = to_map((o["x"].as_f64().unwrap(), o["y"].as_f64().unwrap()));
                let (vx, vy) = (o["vx"].as_f64().unwrap(), o["vy"].as_f64().unwrap());
                o["x"] = json!(x);
                o["y"] = json!(y);
                o["vx"] = json!(c * vx - s * vy);
                o["vy"] = json!(s * vx + c * vy);
                o["heading"] = json!(o["heading"].as_f64().unwrap() + yaw.to_radians());
            }
            f
        })
        .collect();
    let mut junction = skewed();
    junction["map_frame"] = json!({"x": x0, "y": y0, "yaw_deg": yaw});
    let base_context = json!({"control": "right_before_left", "ego_approach": "south",
                              "ego_route": "straight"});
    let mut in_map = base_context.clone();
    in_map["junction"] = junction;
    let mut in_junction = base_context;
    in_junction["junction"] = skewed();
    let want = actions(&base, in_junction, &frames).await;
    let got = actions(&base, in_map, &mapped).await;
    assert_eq!(got, want);
    assert!(want.iter().all(|a| a == "YIELD"), "{want:?}");
    server.shutdown().await;
}

/// The FSM's recommendations over gRPC for an ego stopped at the south line under
/// left-hand right-before-left (so left before right), with a car coming from `from` (the
/// planner's own where the safety check overrode it: the car is not seen slowing).
async fn left_hand_actions(
    server: &rowguard::service::RunningServer,
    from: Approach,
) -> Vec<pb::Action> {
    let mut c = common::grpc(server).await;
    let mut request = rowguard::service::grpc::create_session_to(&common::create(PlannerKind::Fsm));
    let context = request.context.as_mut().unwrap();
    context.control = pb::Control::RightBeforeLeft as i32;
    context.junction = Some(pb::Junction {
        traffic: pb::TrafficSide::Left as i32,
        ..Default::default()
    });
    let id = common::open_with(&mut c, request).await;
    let layout = layout_of(&json!({"traffic": "left"}));
    let ego = ego_at_line(&layout, Approach::South);
    // Traffic keeps left: the ego from the south drives west of the axis.
    assert!(ego.0 < 0.0);
    let mut out = Vec::new();
    for t in 0..3 {
        let t = t as f64;
        let mut f = common::frame(t);
        f.ego = Some(pb::EgoState {
            x: ego.0,
            y: ego.1,
            speed: 0.0,
            heading: ego.2,
        });
        let car = car_on(&layout, from, 20.0, 5.0, t);
        let o = &mut f.objects.as_mut().unwrap().objects[0];
        (o.x, o.y, o.heading, o.vx, o.vy) = (
            car["x"].as_f64().unwrap(),
            car["y"].as_f64().unwrap(),
            car["heading"].as_f64().unwrap(),
            car["vx"].as_f64().unwrap(),
            car["vy"].as_f64().unwrap(),
        );
        let d = common::decide(&mut c, &id, f).await.unwrap();
        let action = match &d.safety {
            Some(s) => {
                assert!(d.safety_override && d.action != pb::Action::Go as i32);
                s.planner_action
            }
            None => d.action,
        };
        out.push(pb::Action::try_from(action).unwrap());
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn under_left_hand_traffic_the_car_on_the_left_goes_first_over_grpc() {
    let server = common::start(CoreConfig::default()).await;
    let from_left = left_hand_actions(&server, Approach::West).await;
    assert!(
        from_left.iter().all(|a| *a == pb::Action::Yield),
        "{from_left:?}"
    );
    let from_right = left_hand_actions(&server, Approach::East).await;
    assert!(
        from_right.iter().all(|a| *a == pb::Action::Go),
        "{from_right:?}"
    );
    // The junction comes back as it was sent.
    let mut c = common::grpc(&server).await;
    let mut request = rowguard::service::grpc::create_session_to(&common::create(PlannerKind::Fsm));
    let junction = pb::Junction {
        traffic: pb::TrafficSide::Left as i32,
        arms: vec![
            pb::Arm {
                approach: pb::Approach::North as i32,
                lanes_in: Some(2),
                ..Default::default()
            },
            pb::Arm {
                approach: pb::Approach::East as i32,
                heading_deg: Some(-10.0),
                crosswalk: Some(false),
                ..Default::default()
            },
            pb::Arm {
                approach: pb::Approach::South as i32,
                stop_line_m: Some(12.0),
                crosswalk_m: vec![6.0, 9.0],
                ..Default::default()
            },
        ],
        map_frame: Some(pb::MapFrame {
            x: 10.0,
            y: -5.0,
            yaw_deg: 90.0,
        }),
    };
    request.context.as_mut().unwrap().junction = Some(junction.clone());
    let session = c
        .create_session(request)
        .await
        .expect("created")
        .into_inner()
        .session
        .unwrap();
    assert_eq!(session.context.unwrap().junction, Some(junction));
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_junction_that_cannot_be_right_is_refused_naming_the_field() {
    let server = common::start(CoreConfig::default()).await;
    let base = common::rest(&server);
    let http = reqwest::Client::new();
    let cases = [
        (
            json!({"arms": [{"approach": "north"}, {"approach": "south"}]}),
            "3 or 4 arms",
        ),
        (
            json!({"arms": [{"approach": "north"}, {"approach": "east", "heading_deg": 120.0},
                            {"approach": "south"}]}),
            "arms[1].heading_deg",
        ),
        (
            json!({"arms": [{"approach": "north"}, {"approach": "east"},
                            {"approach": "south", "stop_line_m": 3.0}]}),
            "arms[2].stop_line_m",
        ),
        (
            json!({"arms": [{"approach": "north", "lane_width_in_m": 1e9}, {"approach": "east"},
                            {"approach": "south"}]}),
            "arms[0].lane_width_in_m",
        ),
        (
            json!({"arms": [{"approach": "north", "lane_widht_m": 3.0}]}),
            "lane_widht_m",
        ),
        (json!({"traffic": "middle"}), "middle"),
        (json!({"map_frame": {"x": 1.0}}), "y"),
        (
            json!({"arms": [{"approach": "north", "control": "stop"}, {"approach": "east"},
                            {"approach": "south"}, {"approach": "west"}]}),
            "arms[0].control",
        ),
    ];
    for (junction, needle) in cases {
        let mut create = serde_json::to_value(common::create(PlannerKind::Fsm)).unwrap();
        create["context"]["control"] = json!("uncontrolled");
        create["context"]["junction"] = junction.clone();
        let r = post_session(&http, &base, &create).await;
        assert_eq!(r.status(), 400, "{junction}");
        let text = r.text().await.unwrap();
        assert!(text.contains(needle), "{junction}: {text}");
    }
    // Over gRPC, a crosswalk band of three numbers.
    let mut c = common::grpc(&server).await;
    let mut request = rowguard::service::grpc::create_session_to(&common::create(PlannerKind::Fsm));
    request.context.as_mut().unwrap().junction = Some(pb::Junction {
        arms: vec![pb::Arm {
            approach: pb::Approach::North as i32,
            crosswalk_m: vec![4.0, 6.0, 8.0],
            ..Default::default()
        }],
        ..Default::default()
    });
    let e = c.create_session(request).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().contains("arms[0].crosswalk_m"),
        "{}",
        e.message()
    );
    server.shutdown().await;
}

#[test]
fn ego_geometry_of_the_builtin_junction_is_the_documented_one() {
    let layout = Layout::default();
    let (x, y, h) = ego_at_line(&layout, Approach::South);
    assert!((x - 1.75).abs() < 1e-9 && (y + 10.25).abs() < 1e-9 && (h - FRAC_PI_2).abs() < 1e-9);
    let (_, _, h) = ego_at_line(&layout, Approach::East);
    assert!((h.cos() - PI.cos()).abs() < 1e-9 && h.sin().abs() < 1e-9);
}
