//! Who goes first, read from one observation: the precedence rules applied to the
//! vehicles an observation shows, as the FSM and the decision's explanation read them.

use super::{Cue, Order, RowModel, RowObservation, VehicleView};
use crate::intersection::zones::{EXITING, IN_BOX, LINE};
use crate::intersection::{Claim, Control, OrderClock, Precedence, Route};

/// The route a turn signal shows (none: straight on).
pub fn route_of(cue: Cue) -> Route {
    match cue {
        Cue::None => Route::Straight,
        Cue::Left => Route::Left,
        Cue::Right => Route::Right,
    }
}

/// Why the vehicle seen in slot `k` goes before the ego, read from one observation as
/// the FSM reads it (`None`: it does not, or nothing is seen there).
pub fn observed_precedence(model: &RowModel, obs: &RowObservation, k: usize) -> Option<Precedence> {
    let VehicleView::Seen {
        zone,
        cue,
        order,
        moving,
        yielding,
        ..
    } = obs.vehicles[k]
    else {
        return None;
    };
    // It has had its turn and stood through it: it is letting the ego go.
    if yielding {
        return None;
    }
    let (ea, er) = (model.context.ego_approach, model.context.ego_route);
    let (va, vr) = (model.slot_approach(k), route_of(cue));
    if model.conflicts().conflict(ea, er, va, vr).is_none()
        || zone <= EXITING
        || obs.ego.zone <= IN_BOX
    {
        return None;
    }
    // The arrivals as the observation orders them: relative, or, before both have
    // arrived, the zones left to the line (first come, first served by distance). A
    // vehicle standing at its line while the ego has yet to arrive came first, though
    // the ego's front is in the line zone too.
    let (other_arrival, ego_arrival) = match order {
        Order::Earlier => (-1.0, 0.0),
        Order::Later => (1.0, 0.0),
        Order::Tie => (0.0, 0.0),
        Order::Unknown if zone == LINE && !moving && obs.ego.arrival.is_none() => (-1.0, 0.0),
        Order::Unknown => (zone as f64, obs.ego.zone.max(0) as f64),
    };
    let claim = |approach, route, committed, arrival| Claim {
        approach,
        route,
        committed,
        arrival,
    };
    let mut clock = OrderClock {
        now: 0.0,
        tie_window: 0.5,
        horizon: 4.0,
        standoff: false,
        traffic: model.layout().traffic(),
    };
    let control = model.context.control;
    if control == Control::RightBeforeLeft {
        // Everyone seen and the ego, by the zones left to their lines.
        let mut waiting = vec![claim(ea, er, false, obs.ego.zone.max(0) as f64)];
        for (j, view) in obs.vehicles.iter().enumerate() {
            if let VehicleView::Seen { zone, cue, .. } = *view {
                let committed = zone <= IN_BOX;
                waiting.push(claim(
                    model.slot_approach(j),
                    route_of(cue),
                    committed,
                    zone as f64,
                ));
            }
        }
        clock.standoff = control.standoff(&waiting, &clock, model.conflicts());
    }
    control.precedence(
        &claim(ea, er, false, ego_arrival),
        &claim(va, vr, zone == IN_BOX, other_arrival),
        &clock,
    )
}
