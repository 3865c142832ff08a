//! The vehicle's plans (mission, geofence, rally points) as the page draws them: downloaded
//! over MAVLink by the page's ground station ([`super::commands::Gcs::download`]) and turned
//! into local NED metres about the vehicle's home (its HOME_POSITION).

use serde_json::{json, Value};
use smh_dialect::smh::{MavCmd, MavFrame, HOME_POSITION_DATA, MISSION_ITEM_INT_DATA};
use smh_firmware::frames::GeoOrigin;

/// Local (north, east) [m] of an item's latitude/longitude, about `home`: the vehicle's own
/// projection (`GeoOrigin::ned_from_global`) from home's position, plus home's local offset.
fn ned(home: &HOME_POSITION_DATA, item: &MISSION_ITEM_INT_DATA) -> [f32; 2] {
    let at = GeoOrigin {
        lat_e7: home.latitude,
        lon_e7: home.longitude,
        alt_mm: home.altitude,
    };
    let (n, e) = at.ned_from_global(item.x, item.y);
    [home.x + n, home.y + e]
}

/// Whether the item's x and y are a latitude and longitude (the global frames; the `_INT`
/// ones are deprecated names, but what ground stations still send in MISSION_ITEM_INT).
#[allow(deprecated)]
fn global(item: &MISSION_ITEM_INT_DATA) -> bool {
    matches!(
        item.frame,
        MavFrame::MAV_FRAME_GLOBAL
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_INT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    )
}

/// The positions of the mission's navigation items (take-off, waypoints, loiters, land) in
/// order; commands without a place (DO_*, a take-off at the current place) are left out.
fn mission_path(home: &HOME_POSITION_DATA, items: &[MISSION_ITEM_INT_DATA]) -> Vec<Value> {
    items
        .iter()
        .filter(|i| (i.command as u32) < 100 && global(i) && (i.x, i.y) != (0, 0))
        .map(|i| json!({"seq": i.seq, "ned": ned(home, i), "command": format!("{:?}", i.command)}))
        .collect()
}

/// Fence polygons (consecutive vertices, as many as the first one's param1 says) and circles
/// (param1: the radius), each inclusion or exclusion.
fn fences(home: &HOME_POSITION_DATA, items: &[MISSION_ITEM_INT_DATA]) -> Vec<Value> {
    let mut out = Vec::new();
    let mut k = 0;
    while k < items.len() {
        let i = &items[k];
        match i.command {
            MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION => {
                let n = (i.param1.max(1.0) as usize).min(items.len() - k);
                let polygon: Vec<_> = items[k..k + n].iter().map(|v| ned(home, v)).collect();
                let inclusion = i.command == MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
                out.push(json!({"inclusion": inclusion, "polygon": polygon}));
                k += n;
            }
            MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
            | MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION => {
                let inclusion = i.command == MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION;
                out.push(
                    json!({"inclusion": inclusion, "centre": ned(home, i), "radius": i.param1}),
                );
                k += 1;
            }
            _ => k += 1,
        }
    }
    out
}

/// The page's plan: `{"mission": [...], "fences": [...], "rally": [[n, e], ...]}`.
pub fn plan_json(
    home: &HOME_POSITION_DATA,
    mission: &[MISSION_ITEM_INT_DATA],
    fence: &[MISSION_ITEM_INT_DATA],
    rally: &[MISSION_ITEM_INT_DATA],
) -> Value {
    let rally: Vec<_> = rally
        .iter()
        .filter(|i| global(i))
        .map(|i| ned(home, i))
        .collect();
    json!({"mission": mission_path(home, mission), "fences": fences(home, fence), "rally": rally})
}

#[cfg(test)]
mod tests {
    use super::*;

    fn home() -> HOME_POSITION_DATA {
        let o = GeoOrigin::default();
        HOME_POSITION_DATA {
            latitude: o.lat_e7,
            longitude: o.lon_e7,
            altitude: o.alt_mm,
            x: 1.0,
            y: -2.0,
            ..Default::default()
        }
    }

    fn at(command: MavCmd, north: f32, east: f32, param1: f32) -> MISSION_ITEM_INT_DATA {
        let (x, y) = GeoOrigin::default().global_from_ned(north, east);
        MISSION_ITEM_INT_DATA {
            command,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            x,
            y,
            param1,
            ..Default::default()
        }
    }

    fn close(v: &Value, n: f32, e: f32) -> bool {
        let (a, b) = (v[0].as_f64().unwrap() as f32, v[1].as_f64().unwrap() as f32);
        (a - n).abs() < 0.02 && (b - e).abs() < 0.02
    }

    #[test]
    fn items_land_at_their_local_offsets_and_fences_are_grouped() {
        let wp = MavCmd::MAV_CMD_NAV_WAYPOINT;
        let mission = [
            at(wp, 5.0, 0.0, 0.0),
            MISSION_ITEM_INT_DATA {
                command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
                ..Default::default()
            },
            at(wp, 5.0, 5.0, 0.0),
        ];
        let inc = MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION;
        let fence = [
            at(inc, -10.0, -10.0, 3.0),
            at(inc, 10.0, -10.0, 3.0),
            at(inc, 0.0, 10.0, 3.0),
            at(MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 3.0, 3.0, 1.5),
        ];
        let rally = [at(MavCmd::MAV_CMD_NAV_RALLY_POINT, -4.0, 2.0, 0.0)];
        let p = plan_json(&home(), &mission, &fence, &rally);
        // Home's local offset (1, -2) is added: the items were placed about the origin, and
        // home is the origin's lat/lon here.
        let m = p["mission"].as_array().unwrap();
        assert_eq!(m.len(), 2, "{p}");
        assert!(
            close(&m[0]["ned"], 6.0, -2.0) && close(&m[1]["ned"], 6.0, 3.0),
            "{p}"
        );
        let f = p["fences"].as_array().unwrap();
        assert_eq!(f.len(), 2, "{p}");
        assert_eq!(f[0]["inclusion"], true);
        assert_eq!(f[0]["polygon"].as_array().unwrap().len(), 3);
        assert_eq!(
            (f[1]["inclusion"].clone(), f[1]["radius"].clone()),
            (json!(false), json!(1.5))
        );
        assert!(close(&f[1]["centre"], 4.0, 1.0), "{p}");
        assert!(close(&p["rally"][0], -3.0, 0.0), "{p}");
    }
}
