//! The battery monitor through the node: BATTERY_STATUS and SYS_STATUS from the power
//! module's samples, PX4's warning levels and `COM_LOW_BAT_ACT` in the air.

mod common;

use common::{texts, Gcs};
use smh_dialect::smh::*;
use smh_firmware::flight::FlightMode;
use smh_firmware::params::Settings;

/// A 3S pack at `cell` volts per cell, resting (0.2 A), for `ticks` ticks.
fn feed(g: &mut Gcs, cell: f32, current: f32, ticks: usize) {
    for _ in 0..ticks {
        assert!(g.node.push_battery(3.0 * cell, current));
        g.tick();
    }
}

fn battery_status(g: &Gcs) -> Vec<BATTERY_STATUS_DATA> {
    g.messages(|m| match m {
        MavMessage::BATTERY_STATUS(b) => Some(b.clone()),
        _ => None,
    })
}

#[test]
fn without_a_power_module_the_battery_is_unknown_and_battery_status_is_not_sent() {
    let mut g = Gcs::new();
    g.ticks(300);
    assert!(battery_status(&g).is_empty());
    let s = g
        .messages(|m| match m {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .pop()
        .expect("SYS_STATUS");
    assert_eq!(
        (s.voltage_battery, s.current_battery, s.battery_remaining),
        (u16::MAX, -1, -1)
    );
}

#[test]
fn battery_status_and_sys_status_carry_the_pack_as_px4_fills_them() {
    let mut g = Gcs::new();
    // 3.825 V a cell at rest: half way between BAT1_V_EMPTY 3.6 and BAT1_V_CHARGED 4.05.
    feed(&mut g, 3.825, 0.0, 300);
    let b = battery_status(&g).pop().expect("BATTERY_STATUS at 1 Hz");
    assert_eq!(b.voltages[..4], [3825, 3825, 3825, u16::MAX]);
    assert_eq!((b.battery_remaining, b.current_battery), (50, 0));
    assert_eq!(
        b.charge_state,
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
    );
    assert_eq!(b.fault_bitmask, MavBatteryFault::empty());
    assert_eq!(b.mavtype, MavBatteryType::MAV_BATTERY_TYPE_LIPO);
    let n = battery_status(&g).len();
    assert!((2..=4).contains(&n), "{n} in 3 s");
    let s = g
        .messages(|m| match m {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .pop()
        .unwrap();
    assert_eq!((s.voltage_battery, s.battery_remaining), (11_475, 50));
    assert!(s
        .onboard_control_sensors_health
        .contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY));
    // A sample that is not a number is refused and changes nothing.
    assert!(!g.node.push_battery(f32::NAN, 1.0));
    assert_eq!(g.node.battery().unwrap().remaining, 0.5);
}

#[test]
fn with_the_capacity_set_the_charge_drawn_counts_and_the_time_left_follows_the_current() {
    let mut s = Settings::default();
    s.battery.capacity_mah = 1000.0;
    let mut g = Gcs::with(s);
    // 10 A for 36 s draws 100 mAh: 90 % left by charge (the full-pack voltage says 100 %).
    feed(&mut g, 4.2, 10.0, 3600);
    let b = g.node.battery().unwrap();
    assert!((b.consumed_mah - 100.0).abs() < 0.5, "{b:?}");
    assert!((b.remaining - 0.9).abs() < 0.005, "{b:?}");
    let t = b.time_remaining_s.expect("known capacity");
    // 900 mAh at 10 A: 324 s.
    assert!((t - 324.0).abs() < 3.0, "{b:?}");
}

/// Per-cell voltage under `current` that the monitor reads as `remaining` (PX4's defaults:
/// 3.6-4.05 V, 5 mOhm a cell of load compensation).
fn cell_for(remaining: f32, current: f32) -> f32 {
    3.6 + 0.45 * remaining - current * 0.005
}

fn count(g: &Gcs, text: &str) -> usize {
    texts(g).iter().filter(|t| t.as_str() == text).count()
}

#[test]
fn low_warns_critical_returns_emergency_lands_with_com_low_bat_act_3() {
    let mut s = Settings::default();
    s.flight.low_battery_action = smh_firmware::flight::LowBatteryAction::ReturnThenLand;
    let mut g = Gcs::airborne_with(s);
    let flying = g.node.flight().mode();
    feed(&mut g, cell_for(0.5, 12.0), 12.0, 300);
    assert_eq!(g.node.flight().mode(), flying);
    feed(&mut g, cell_for(0.10, 12.0), 12.0, 600);
    assert_eq!(
        count(&g, "Low battery level! Return advised"),
        1,
        "{:?}",
        texts(&g)
    );
    assert_eq!(g.node.flight().mode(), flying, "low is a warning only");
    feed(&mut g, cell_for(0.06, 12.0), 12.0, 600);
    assert_eq!(
        count(&g, "Critical battery level! Executing RTL"),
        1,
        "{:?}",
        texts(&g)
    );
    assert_eq!(g.node.flight().mode(), FlightMode::Rtl);
    let b = battery_status(&g).pop().unwrap();
    assert_eq!(
        b.charge_state,
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL
    );
    feed(&mut g, cell_for(0.02, 12.0), 12.0, 300);
    assert_eq!(
        count(&g, "Emergency battery level! Landing"),
        1,
        "{:?}",
        texts(&g)
    );
    assert_eq!(g.node.flight().mode(), FlightMode::Land);
    // The level never falls back (a resting pack recovers its voltage): no new event.
    feed(&mut g, 4.2, 0.0, 300);
    assert_eq!(
        g.node.battery().unwrap().warning,
        smh_firmware::flight::BatteryWarning::Emergency
    );
    assert_eq!(count(&g, "Emergency battery level! Landing"), 1);
}

#[test]
fn with_the_default_action_the_levels_are_reported_and_the_flight_goes_on() {
    let mut g = Gcs::airborne();
    let flying = g.node.flight().mode();
    feed(&mut g, cell_for(0.5, 12.0), 12.0, 100);
    feed(&mut g, cell_for(0.02, 12.0), 12.0, 900);
    let t = texts(&g);
    assert!(
        t.iter().any(|t| t == "Low battery level! Return advised"),
        "{t:?}"
    );
    assert!(
        t.iter().any(|t| t == "Emergency battery level! Land now"),
        "{t:?}"
    );
    assert_eq!(g.node.flight().mode(), flying);
    let s = g
        .messages(|m| match m {
            MavMessage::SYS_STATUS(s) => Some(s.clone()),
            _ => None,
        })
        .pop()
        .unwrap();
    assert!(!s
        .onboard_control_sensors_health
        .contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY));
}

#[test]
fn a_board_takes_the_power_module_from_smh_hil_sensors() {
    let mut g = Gcs::new();
    let mut m = SMH_HIL_SENSORS_DATA {
        time_usec: 20_000,
        gyro_lsb: 1e-3,
        accel_lsb: 4.8e-3,
        period_us: 2_000,
        count: 5,
        battery_voltage: 12.3,
        battery_current: 11.5,
        flags: SmhHilSensorsFlags::SMH_HIL_SENSORS_FLAGS_BATTERY,
        ..Default::default()
    };
    for i in 0..5 {
        m.accel[3 * i + 2] = -2048;
    }
    g.send(&MavMessage::SMH_HIL_SENSORS(m.clone()));
    let b = g.node.battery().expect("the batch's power module");
    assert_eq!((b.voltage_v, b.current_a), (12.3, 11.5));
    // Without the flag the fields are not a sample.
    let mut g = Gcs::new();
    m.flags = SmhHilSensorsFlags::empty();
    g.send(&MavMessage::SMH_HIL_SENSORS(m));
    assert!(g.node.battery().is_none());
}

#[test]
fn an_injected_battery_failure_reads_the_pack_empty_and_the_failsafe_follows() {
    let mut s = Settings {
        failure_injection: true,
        ..Settings::default()
    };
    // COM_LOW_BAT_ACT 2: land at critical.
    s.flight.low_battery_action = smh_firmware::flight::LowBatteryAction::Land;
    let mut g = Gcs::airborne_with(s);
    feed(&mut g, 4.0, 10.0, 100);
    assert_eq!(
        g.node.battery().unwrap().warning,
        smh_firmware::flight::BatteryWarning::None
    );
    // PX4's `failure battery off` (FAILURE_UNIT_SYSTEM_BATTERY 100, FAILURE_TYPE_OFF).
    let r = g.command(
        MavCmd::MAV_CMD_INJECT_FAILURE,
        [100.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    // The monitor filters the voltage over about 1 s.
    feed(&mut g, 4.0, 10.0, 600);
    let b = g.node.battery().unwrap();
    assert!(b.remaining < 0.01, "the pack reads empty: {}", b.remaining);
    assert_eq!(b.warning, smh_firmware::flight::BatteryWarning::Emergency);
    assert_eq!(g.node.flight().mode(), FlightMode::Land);
    assert!(
        texts(&g).iter().any(|t| t.contains("attery")),
        "{:?}",
        texts(&g)
    );
    let last = battery_status(&g).pop().unwrap();
    assert_eq!(
        last.charge_state,
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY
    );
}

#[test]
fn arming_is_refused_with_the_battery_critical() {
    let mut g = Gcs::new();
    // 3.63 V a cell at rest: 7 % between 3.6 and 4.05, below BAT_CRIT_THR (7 %)... at 6.7 %.
    feed(&mut g, 3.63, 0.0, 100);
    assert!(g.node.battery().unwrap().warning >= smh_firmware::flight::BatteryWarning::Critical);
    let r = g.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_DENIED);
    assert!(
        texts(&g)
            .iter()
            .any(|t| t == "Arming denied: battery critical"),
        "{:?}",
        texts(&g)
    );
    assert!(!g.armed());
    // Forced (param2 21196), as PX4: armed.
    let r = g.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
}
