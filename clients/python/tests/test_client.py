"""The Python client against a real rowguard server (started from ROWGUARD_BIN, default
the repository's target/release/rowguard) on free loopback ports."""
import os
import pathlib
import re
import signal
import subprocess
import sys

import grpc
import pytest

from rowguard_client import GrpcClient, RestClient, RestError, action_name, read_recording, pb

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent.parent.parent
EXAMPLES = HERE.parent / "examples"
RECORDING = EXAMPLES / "paper60-scenario0.jsonl"
sys.path.insert(0, str(EXAMPLES))

import post_rest  # noqa: E402
import stream_grpc  # noqa: E402


def _serve(*extra):
    """Starts `rowguard serve` on free loopback ports; returns the process and its
    (gRPC, REST) addresses."""
    binary = os.environ.get("ROWGUARD_BIN", str(ROOT / "target" / "release" / "rowguard"))
    proc = subprocess.Popen(
        [binary, "serve", "--grpc-addr", "127.0.0.1:0", "--http-addr", "127.0.0.1:0",
         "--warm-up", "false", *extra],
        stderr=subprocess.PIPE, text=True,
        env={k: v for k, v in os.environ.items()
             if not k.startswith("OTEL_") and not k.startswith("ROWGUARD_")},
    )
    addresses = None
    for line in proc.stderr:
        m = re.search(r"grpc_addr=(\S+) http_addr=(\S+)", line)
        if m:
            addresses = m.group(1), m.group(2)
            break
    assert addresses, "the server logs its addresses"
    return proc, addresses


def _stop(proc):
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0


@pytest.fixture(scope="module")
def server():
    proc, addresses = _serve()
    yield addresses
    _stop(proc)


TOKEN = "python-client-token-0123456789"


@pytest.fixture(scope="module")
def secure_server(tmp_path_factory):
    """A server that wants TLS (a throwaway CA made with openssl) and a bearer token."""
    d = tmp_path_factory.mktemp("pki")
    run = lambda *a: subprocess.run(a, cwd=d, check=True, capture_output=True)  # noqa: E731
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"]
    run("openssl", "req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem",
        "-subj", "/CN=rowguard test CA", "-days", "1")
    run("openssl", "req", *ec, "-keyout", "server.key", "-out", "server.csr",
        "-subj", "/CN=localhost")
    (d / "san.ext").write_text("subjectAltName=DNS:localhost\n")
    run("openssl", "x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
        "-CAcreateserial", "-out", "server.pem", "-days", "1", "-extfile", "san.ext")
    (d / "token").write_text(TOKEN + "\n")
    proc, (grpc_addr, http_addr) = _serve(
        "--tls-cert", str(d / "server.pem"), "--tls-key", str(d / "server.key"),
        "--auth-token-file", str(d / "token"))
    port = lambda a: a.rsplit(":", 1)[1]  # noqa: E731
    yield f"localhost:{port(grpc_addr)}", f"https://localhost:{port(http_addr)}", d / "ca.pem"
    _stop(proc)


def test_the_grpc_example_streams_every_frame_in_order(server):
    _, frames = read_recording(RECORDING)
    session_id, decisions = stream_grpc.run(server[0], RECORDING)
    assert len(session_id) == 32
    assert [d.frame_index for d in decisions] == list(range(len(frames)))
    assert all(action_name(d) in ("STOP", "YIELD", "GO") for d in decisions)
    assert all(0.0 <= d.confidence <= 1.0 for d in decisions)
    # QMDP values every action.
    assert all(len(d.action_values) == 3 for d in decisions if not d.degraded)


def test_rest_and_grpc_give_the_same_decisions(server):
    _, grpc_decisions = stream_grpc.run(server[0], RECORDING)
    _, rest_decisions = post_rest.run("http://" + server[1], RECORDING)
    assert [action_name(d) for d in grpc_decisions] == [d["action"] for d in rest_decisions]
    assert [d.confidence for d in grpc_decisions] == [d["confidence"] for d in rest_decisions]


def test_errors_carry_status_and_field(server):
    client = GrpcClient(server[0])
    request, frames = read_recording(RECORDING)
    session = client.create_session(request)
    bad = dict(frames[0], ego=dict(frames[0]["ego"], x=float("nan")))
    with pytest.raises(grpc.RpcError) as e:
        client.decide(session.session_id, bad)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "frame.ego.x" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        client.decide("0" * 32, frames[0])
    assert e.value.code() == grpc.StatusCode.NOT_FOUND
    # The rejected frame left the session as it was.
    assert client.session(session.session_id).frames == 0
    assert client.decide(session.session_id, frames[0]).frame_index == 0
    client.close()

    rest = RestClient("http://" + server[1])
    with pytest.raises(RestError) as e:
        rest.decide("nope", frames[0])
    assert (e.value.status, e.value.code) == (404, "not_found")
    planners = [p["planner"] for p in rest.planners()]
    assert planners == ["fsm", "qmdp", "pomcp", "despot"]


def test_gzip_and_planner_list_over_grpc(server):
    client = GrpcClient(server[0], gzip=True)
    names = [p.name for p in client.planners()]
    assert names == ["fsm", "qmdp", "pomcp", "despot"]
    assert client.planners()[2].planner == pb.PLANNER_POMCP
    client.close()


def test_tls_and_the_token_over_grpc(secure_server):
    target, _, ca = secure_server
    client = GrpcClient(target, token=TOKEN, root_certificates=ca.read_bytes())
    request, frames = read_recording(RECORDING)
    session = client.create_session(request)
    decisions = list(client.drive(session.session_id, frames[:5]))
    assert [d.frame_index for d in decisions] == list(range(5))
    client.close()
    anonymous = GrpcClient(target, root_certificates=ca.read_bytes())
    with pytest.raises(grpc.RpcError) as e:
        anonymous.planners()
    assert e.value.code() == grpc.StatusCode.UNAUTHENTICATED
    assert e.value.details() == "missing or invalid bearer token"
    anonymous.close()
    # The plaintext client reaches nothing on the TLS port.
    plain = GrpcClient(target, token=TOKEN)
    with pytest.raises(grpc.RpcError) as e:
        plain.stub.ListPlanners(pb.ListPlannersRequest(), metadata=plain.metadata, timeout=5)
    assert e.value.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)
    plain.close()


def test_tls_and_the_token_over_rest(secure_server):
    _, base, ca = secure_server
    client = RestClient(base, token=TOKEN, cafile=str(ca))
    request, frames = read_recording(RECORDING)
    info = client.create_session(request)
    assert client.decide(info["session_id"], frames[0])["frame_index"] == 0
    with pytest.raises(RestError) as e:
        RestClient(base, cafile=str(ca)).session(info["session_id"])
    assert (e.value.status, e.value.code) == (401, "unauthenticated")


def planner_action_grpc(decision):
    """The planner's recommendation of a protobuf decision: the one the safety check
    overrode, where it did."""
    if decision.safety_override:
        assert decision.action != pb.ACTION_GO and decision.safety.track_id == 4
        return pb.Action.Name(decision.safety.planner_action).removeprefix("ACTION_")
    return action_name(decision)


def planner_action_rest(decision):
    """The same of a REST decision."""
    if decision.get("safety_override"):
        assert decision["action"] != "GO" and decision["safety"]["track_id"] == 4
        return decision["safety"]["planner_action"]
    return decision["action"]


def test_every_rule_set_over_both_transports(server):
    """Each rule set names the same context over gRPC and REST; the FSM on the same frames
    recommends GO under first come, first served and yields to the car on its right under
    right before left (it arrives later). The car keeps its speed, so the safety check may
    hold a GO (the answer then names the car): the planner's recommendation is compared."""
    request, _ = read_recording(RECORDING)
    frames = [{"timestamp_s": float(t),
               "ego": {"x": 1.75, "y": -10.25, "speed": 0.0, "heading": 1.5707963},
               "objects": {"objects": [{"id": 4, "class": "vehicle", "x": 29.75 - 5.0 * t,
                                        "y": 1.75, "vx": -5.0, "heading": 3.1415927}]}}
              for t in range(3)]
    grpc_client, rest = GrpcClient(server[0]), RestClient("http://" + server[1])
    actions = {}
    for control in ["uncontrolled", "all_way_stop", "right_before_left",
                    "priority_north_south", "priority_east_west"]:
        r = dict(request, planner="fsm",
                 context=dict(request["context"], control=control, ego_approach="south"))
        session = grpc_client.create_session(r)
        assert session.context.control == getattr(pb, "CONTROL_" + control.upper())
        by_grpc = [planner_action_grpc(grpc_client.decide(session.session_id, f)) for f in frames]
        info = rest.create_session(r)
        assert info["context"]["control"] == control
        by_rest = [planner_action_rest(rest.decide(info["session_id"], f)) for f in frames]
        assert by_grpc == by_rest, control
        actions[control] = by_grpc[-1]
    grpc_client.close()
    assert actions["uncontrolled"] == "GO"
    assert actions["right_before_left"] == "YIELD"


def test_a_described_junction_over_both_transports(server):
    """A T junction (priority road north-south, yield sign on the east stem) reaches the
    service whole over gRPC and REST, and the FSM on the stem waits for a car on the
    through road the same way over both."""
    request, _ = read_recording(RECORDING)
    junction = {"arms": [{"approach": "north", "control": "priority", "lanes_in": 2},
                         {"approach": "east", "control": "yield", "lane_width_in_m": 3.0,
                          "stop_line_m": 9.0, "crosswalk_m": [3.5, 6.5]},
                         {"approach": "south", "control": "priority"}],
                "traffic": "right"}
    r = dict(request, planner="fsm",
             context=dict(request["context"], control="priority_north_south",
                          ego_approach="east", ego_route="left", junction=junction))
    # The ego stopped with its front 0.5 m before the east line (9 m out), a car on the
    # north arm's inner lane about 20 m before its line (7 m out) coming at 8 m/s.
    frames = [{"timestamp_s": float(t),
               "ego": {"x": 11.75, "y": 1.5, "speed": 0.0, "heading": 3.1415927},
               "objects": {"objects": [{"id": 4, "class": "car", "x": -1.75,
                                        "y": 29.75 - 8.0 * t, "vy": -8.0,
                                        "heading": -1.5707963}]}}
              for t in range(3)]
    grpc_client, rest = GrpcClient(server[0]), RestClient("http://" + server[1])
    session = grpc_client.create_session(r)
    arms = session.context.junction.arms
    assert [pb.Approach.Name(a.approach) for a in arms] == ["APPROACH_NORTH", "APPROACH_EAST", "APPROACH_SOUTH"]
    assert arms[1].control == pb.ARM_CONTROL_YIELD and arms[1].stop_line_m == 9.0
    assert list(arms[1].crosswalk_m) == [3.5, 6.5] and arms[0].lanes_in == 2
    assert not arms[0].HasField("heading_deg")
    by_grpc = [action_name(grpc_client.decide(session.session_id, f)) for f in frames]
    info = rest.create_session(r)
    assert info["context"]["junction"] == junction
    by_rest = [rest.decide(info["session_id"], f)["action"] for f in frames]
    assert by_grpc == by_rest
    assert "GO" not in by_grpc, by_grpc
    # A route into the missing west arm is refused by name over both.
    bad = dict(r, context=dict(r["context"], ego_route="straight"))
    with pytest.raises(grpc.RpcError) as e:
        grpc_client.create_session(bad)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "context.ego_route" in e.value.details()
    with pytest.raises(RestError) as e:
        rest.create_session(bad)
    assert e.value.status == 400 and "context.ego_route" in str(e.value)
    with pytest.raises(ValueError, match="lane_widht_m"):
        grpc_client.create_session(dict(r, context=dict(r["context"], junction={"arms": [{"approach": "north", "lane_widht_m": 3}]})))
    grpc_client.close()

