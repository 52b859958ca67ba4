"""The synchronous gRPC client and the REST client against a real server: the same
results over both, one exception hierarchy, timeouts, context managers."""
from __future__ import annotations

import dataclasses
import socket
from typing import Any

import grpc
import pytest

import post_rest
import stream_grpc
from conftest import RECORDING, TOKEN
from rowguard_client import (Aborted, Decision, DeadlineExceeded, GrpcClient, InvalidArgument,
                             NotFound, RestClient, RowguardError, Unauthenticated, Unavailable,
                             read_recording)
from rowguard_client.errors import from_rest


def without_timings(d: Decision) -> Decision:
    """A decision less its wall-clock timings, which differ from run to run."""
    return dataclasses.replace(d, timings=dataclasses.replace(
        d.timings, validate_ms=0, perception_ms=0, belief_ms=0, plan_ms=0, total_ms=0))


def test_the_grpc_example_streams_every_frame_in_order(server: tuple[str, str]) -> None:
    _, frames = read_recording(RECORDING)
    session_id, decisions = stream_grpc.run(server[0], RECORDING)
    assert len(session_id) == 32
    assert [d.frame_index for d in decisions] == list(range(len(frames)))
    assert all(d.action in ("STOP", "YIELD", "GO") for d in decisions)
    assert all(0.0 <= d.confidence <= 1.0 for d in decisions)
    # QMDP values every action.
    assert all(len(d.action_values) == 3 for d in decisions if not d.degraded)
    assert all(d.timings.total_ms > 0 for d in decisions)


def test_rest_and_grpc_give_the_same_results(server: tuple[str, str]) -> None:
    _, by_grpc = stream_grpc.run(server[0], RECORDING)
    _, by_rest = post_rest.run(server[1], RECORDING)
    assert [without_timings(d) for d in by_grpc] == [without_timings(d) for d in by_rest]
    assert any(d.intents for d in by_grpc)
    with GrpcClient(server[0]) as g, RestClient(server[1]) as r:
        assert g.planners() == r.planners()
        request, frames = read_recording(RECORDING)
        a, b = g.create_session(request), r.create_session(request)
        for s in (a, b):
            g.decide(a.session_id, frames[0]) if s is a else r.decide(b.session_id, frames[0])
        a, b = g.session(a.session_id), r.session(b.session_id)
        assert dataclasses.replace(a, session_id="", idle_s=0) == \
            dataclasses.replace(b, session_id="", idle_s=0)
        assert a.settings.seed == 10834399201619998531 and a.belief is not None
        g.close_session(a.session_id)
        r.close_session(b.session_id)


def test_list_sessions_over_both_transports(server: tuple[str, str]) -> None:
    request, _ = read_recording(RECORDING)
    with GrpcClient(server[0]) as g, RestClient(server[1]) as r:
        opened = {g.create_session(request).session_id for _ in range(2)}
        for listed in (g.list_sessions(), r.list_sessions()):
            assert opened <= {s.session_id for s in listed}
        for s in opened:
            assert g.close_session(s).frames == 0
        assert not opened & {s.session_id for s in r.list_sessions()}


def test_errors_are_one_hierarchy_with_the_service_code(server: tuple[str, str]) -> None:
    request, frames = read_recording(RECORDING)
    bad = dict(frames[0], ego=dict(frames[0]["ego"], x=float("nan")))
    with GrpcClient(server[0]) as g, RestClient(server[1]) as r:
        for client in (g, r):
            session = client.create_session(request)
            with pytest.raises(InvalidArgument) as e:
                client.decide(session.session_id, bad)  # type: ignore[arg-type]
            assert e.value.code == "invalid_argument" and "ego.x" in e.value.message
            with pytest.raises(NotFound) as n:
                client.decide("0" * 32, frames[0])
            assert n.value.code == "not_found"
            assert isinstance(n.value, RowguardError) and isinstance(n.value, LookupError)
            # The rejected frame left the session as it was.
            assert client.session(session.session_id).frames == 0
            assert client.decide(session.session_id, frames[0]).frame_index == 0
        assert n.value.http_status == 404 and n.value.grpc_status is None
    # A missing field is named before anything is sent, not a KeyError.
    no_speed: Any = dict(frames[0], ego={"x": 1.0, "y": 2.0})
    with GrpcClient(server[0]) as g:
        with pytest.raises(InvalidArgument, match=r"frame\.ego\.speed: missing"):
            g.decide("0" * 32, no_speed)
        with pytest.raises(InvalidArgument, match=r"frame: unknown field lidr"):
            g.decide("0" * 32, dict(frames[0], lidr=[]))  # type: ignore[typeddict-unknown-key]


def test_timeouts_and_context_managers(server: tuple[str, str], silent_address: str) -> None:
    with GrpcClient(server[0]) as g:
        assert g.planners()
    # Leaving the block closed the channel.
    with pytest.raises(ValueError):
        g.planners()
    # A server that accepts and never answers: each call gives up at its timeout.
    address = silent_address
    with GrpcClient(address, timeout=5) as g:
        with pytest.raises(DeadlineExceeded) as e:
            g.planners(timeout=0.3)
        assert e.value.grpc_status == grpc.StatusCode.DEADLINE_EXCEEDED
    with RestClient("http://" + address, timeout=0.3) as r:
        with pytest.raises(DeadlineExceeded):
            r.planners()
    # Nothing listening: unavailable, over both.
    closed = socket.socket()
    closed.bind(("127.0.0.1", 0))
    nowhere = "127.0.0.1:%d" % closed.getsockname()[1]
    with pytest.raises(Unavailable):
        RestClient("http://" + nowhere, timeout=1).planners()
    with GrpcClient(nowhere, timeout=1) as g:
        with pytest.raises((Unavailable, DeadlineExceeded)):
            g.planners()
    closed.close()


def test_gzip_and_planner_list_over_grpc(server: tuple[str, str]) -> None:
    with GrpcClient(server[0], gzip=True) as client:
        names = [p.planner for p in client.planners()]
        assert names == ["fsm", "qmdp", "pomcp", "despot"]
        assert client.planners()[2].defaults.simulations == 150


def test_latest_frame_wins_on_a_stream_and_the_skipped_are_counted(
        server: tuple[str, str]) -> None:
    request, frames = read_recording(RECORDING)
    # A slow session (POMCP at 100 000 simulations) under the default backlog, "latest".
    slow = {**request, "planner": "pomcp",
            "settings": {**request["settings"], "simulations": 100_000, "deadline_ms": 1000,
                         "backlog": "latest"}}
    sent = frames[:10]
    with GrpcClient(server[0]) as client:
        session = client.create_session(slow)
        assert session.settings.backlog == "latest"
        decisions = list(client.drive(session.session_id, sent))
    assert len(decisions) < len(sent), [d.frame_index for d in decisions]
    assert decisions[-1].frame_index == len(sent) - 1
    assert sum(d.frames_skipped for d in decisions) + len(decisions) == len(sent)
    # A unary frame superseded while it waited is REST's 409 with code "aborted".
    assert isinstance(from_rest(409, "aborted", "superseded"), Aborted)


def test_tls_and_the_token_over_grpc(secure_server: tuple[str, str, Any]) -> None:
    target, _, ca = secure_server
    request, frames = read_recording(RECORDING)
    with GrpcClient(target, token=TOKEN, root_certificates=ca.read_bytes()) as client:
        session = client.create_session(request)
        decisions = list(client.drive(session.session_id, frames[:5]))
        assert [d.frame_index for d in decisions] == list(range(5))
    with GrpcClient(target, root_certificates=ca.read_bytes()) as anonymous:
        with pytest.raises(Unauthenticated) as e:
            anonymous.planners()
        assert e.value.message == "missing or invalid bearer token"
    # The plaintext client reaches nothing on the TLS port.
    with GrpcClient(target, token=TOKEN, timeout=5) as plain:
        with pytest.raises((Unavailable, DeadlineExceeded)):
            plain.planners()


def test_tls_and_the_token_over_rest(secure_server: tuple[str, str, Any]) -> None:
    _, base, ca = secure_server
    request, frames = read_recording(RECORDING)
    with RestClient(base, token=TOKEN, cafile=str(ca)) as client:
        info = client.create_session(request)
        assert client.decide(info.session_id, frames[0]).frame_index == 0
    with pytest.raises(Unauthenticated) as e:
        RestClient(base, cafile=str(ca)).session(info.session_id)
    assert e.value.http_status == 401


def planner_action(decision: Decision) -> str:
    """The planner's recommendation: the one the safety check overrode, where it did."""
    if decision.safety_override:
        assert decision.safety is not None
        assert decision.action != "GO" and decision.safety.track_id == 4
        return decision.safety.planner_action
    return decision.action


def test_every_rule_set_over_both_transports(server: tuple[str, str]) -> None:
    """Each rule set names the same context over gRPC and REST; the FSM on the same frames
    recommends GO under first come, first served and yields to the car on its right under
    right before left (it arrives later). The car keeps its speed, so the safety check may
    hold a GO (the answer then names the car): the planner's recommendation is compared."""
    request, _ = read_recording(RECORDING)
    frames: list[Any] = [
        {"timestamp_s": float(t),
         "ego": {"x": 1.75, "y": -10.25, "speed": 0.0, "heading": 1.5707963},
         "objects": {"objects": [{"id": 4, "class": "vehicle", "x": 29.75 - 5.0 * t,
                                  "y": 1.75, "vx": -5.0, "heading": 3.1415927}]}}
        for t in range(3)]
    actions = {}
    with GrpcClient(server[0]) as g, RestClient(server[1]) as rest:
        for control in ["uncontrolled", "all_way_stop", "right_before_left",
                        "priority_north_south", "priority_east_west"]:
            r: Any = dict(request, planner="fsm",
                          context=dict(request["context"], control=control,
                                       ego_approach="south"))
            session = g.create_session(r)
            info = rest.create_session(r)
            assert session.context == info.context and info.context["control"] == control
            by_grpc = [planner_action(g.decide(session.session_id, f)) for f in frames]
            by_rest = [planner_action(rest.decide(info.session_id, f)) for f in frames]
            assert by_grpc == by_rest, control
            actions[control] = by_grpc[-1]
    assert actions["uncontrolled"] == "GO"
    assert actions["right_before_left"] == "YIELD"


def test_decisions_explain_themselves_over_both_transports(server: tuple[str, str]) -> None:
    """The car stopped at the east line goes first under right before left: both clients
    give the rule, the caller's track id and the time gap, and key the intent by it."""
    request, _ = read_recording(RECORDING)
    track = 4_000_000_017
    frames: list[Any] = [
        {"timestamp_s": float(t),
         "ego": {"x": 1.75, "y": -10.25, "speed": 0.0, "heading": 1.5707963},
         "objects": {"objects": [{"id": track, "class": "car", "x": 10.25, "y": 1.75,
                                  "heading": 3.1415927}]}}
        for t in range(3)]
    r: Any = dict(request, planner="fsm",
                  context=dict(request["context"], control="right_before_left",
                               ego_approach="south"))
    with GrpcClient(server[0]) as g, RestClient(server[1]) as rest:
        a, b = g.create_session(r), rest.create_session(r)
        for f in frames:
            by_grpc, by_rest = g.decide(a.session_id, f), rest.decide(b.session_id, f)
        for d in (by_grpc, by_rest):
            assert d.action == "YIELD" and d.explanation is not None
            e = d.explanation
            assert (e.rule, e.track_id, e.approach) == ("precedence_to_the_right", track, "east")
            assert e.time_gap_s is not None and f"vehicle {track}" in d.reason
            assert any(i.track_id == track and i.approach == "east" for i in d.intents)
        assert by_grpc.explanation == by_rest.explanation


def test_a_described_junction_over_both_transports(server: tuple[str, str]) -> None:
    """A T junction (priority road north-south, yield sign on the east stem) reaches the
    service whole over gRPC and REST, and the FSM on the stem waits for a car on the
    through road the same way over both."""
    request, _ = read_recording(RECORDING)
    junction = {"arms": [{"approach": "north", "control": "priority", "lanes_in": 2},
                         {"approach": "east", "control": "yield", "lane_width_in_m": 3.0,
                          "stop_line_m": 9.0, "crosswalk_m": [3.5, 6.5]},
                         {"approach": "south", "control": "priority"}],
                "traffic": "right"}
    r: Any = dict(request, planner="fsm",
                  context=dict(request["context"], control="priority_north_south",
                               ego_approach="east", ego_route="left", junction=junction))
    # The ego stopped with its front 0.5 m before the east line (9 m out), a car on the
    # north arm's inner lane about 20 m before its line (7 m out) coming at 8 m/s.
    frames: list[Any] = [
        {"timestamp_s": float(t), "ego": {"x": 11.75, "y": 1.5, "speed": 0.0,
                                          "heading": 3.1415927},
         "objects": {"objects": [{"id": 4, "class": "car", "x": -1.75, "y": 29.75 - 8.0 * t,
                                  "vy": -8.0, "heading": -1.5707963}]}}
        for t in range(3)]
    with GrpcClient(server[0]) as g, RestClient(server[1]) as rest:
        session, info = g.create_session(r), rest.create_session(r)
        assert session.context["junction"] == junction == info.context["junction"]
        by_grpc = [g.decide(session.session_id, f).action for f in frames]
        by_rest = [rest.decide(info.session_id, f).action for f in frames]
        assert by_grpc == by_rest
        assert "GO" not in by_grpc, by_grpc
        # A route into the missing west arm is refused by name over both.
        bad = dict(r, context=dict(r["context"], ego_route="straight"))
        for client in (g, rest):
            with pytest.raises(InvalidArgument) as e:
                client.create_session(bad)
            assert "context.ego_route" in e.value.message
        typo: Any = dict(r, context=dict(r["context"], junction={
            "arms": [{"approach": "north", "lane_widht_m": 3}]}))
        with pytest.raises(InvalidArgument, match="lane_widht_m"):
            g.create_session(typo)




def test_a_rate_limit_is_resource_exhausted_with_its_delay() -> None:
    from conftest import serve, stop
    from rowguard_client import ResourceExhausted
    proc, (grpc_addr, http_addr) = serve("--frame-rate-hz", "0.5", "--frame-burst", "1")
    try:
        request, frames = read_recording(RECORDING)
        with GrpcClient(grpc_addr) as g, RestClient("http://" + http_addr) as r:
            for client in (g, r):
                session = client.create_session(request)
                client.decide(session.session_id, frames[0])
                with pytest.raises(ResourceExhausted) as e:
                    client.decide(session.session_id, frames[1])
                assert e.value.code == "resource_exhausted" and "rate" in e.value.message
            # REST says when to come back (Retry-After), in seconds.
            assert e.value.http_status == 429
            assert e.value.retry_after_s is not None and 0 < e.value.retry_after_s <= 2
    finally:
        stop(proc)
