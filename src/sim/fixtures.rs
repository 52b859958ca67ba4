//! Test fixtures of the simulator: a world at a given moment, and vehicles placed on it.

use super::world::{CAR_LENGTH, Kinematics, Vehicle, World};
use crate::intersection::{Approach, ConflictTable, Control, Layout, Route};

/// The default layout at `time` under `control`, with `vehicles` and nobody else.
pub(crate) fn world(control: Control, time: f64, vehicles: Vec<Vehicle>) -> World {
    let layout = Layout::default();
    World {
        time,
        conflicts: ConflictTable::new(&layout),
        layout,
        control,
        slippery: false,
        kinematics: Kinematics::default(),
        vehicles,
        pedestrians: Vec::new(),
        collisions: Vec::new(),
        near_misses: Vec::new(),
    }
}

/// A compliant vehicle cruising at 8 m/s, at arc length `s` and speed `v`.
pub(crate) fn car(id: usize, approach: Approach, route: Route, s: f64, v: f64) -> Vehicle {
    Vehicle {
        id,
        approach,
        route,
        s,
        v,
        cruise: 8.0,
        stop_runner: false,
        arrived_at: None,
        stopped_at_line: false,
        entered_at: None,
        cleared_at: None,
        free_arrival: 0.0,
        accel: 0.0,
        length: CAR_LENGTH,
        profile: Default::default(),
        free_since: None,
    }
}

/// A vehicle stopped half a metre before its line since `arrived`.
pub(crate) fn waiting(id: usize, approach: Approach, route: Route, arrived: f64) -> Vehicle {
    Vehicle {
        arrived_at: Some(arrived),
        stopped_at_line: true,
        free_arrival: arrived,
        ..car(id, approach, route, -0.5, 0.0)
    }
}
