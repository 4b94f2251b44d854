//! Scenarios: a reference trajectory and a fault injected at a given time.
//!
//! Every scenario flies the same figure-eight (a lemniscate of Gerono, 6 m × 3 m at 2 m
//! altitude, 12 s per lap, 2.2 m/s peak speed after a 4 s smooth spin-up). The fault starts at
//! [`DEFAULT_FAULT_TIME_S`] (20 s of a 60 s flight):
//!
//! | name | fault |
//! |---|---|
//! | `nominal` | none (calm air) |
//! | `wind-gust` | a `1 − cos` gust, peak (8, 5, −1.5) m/s (9.6 m/s), 3 s long |
//! | `turbulence` | mean wind 4 m/s blowing toward 30° from +x plus light Dryden turbulence (MIL-F-8785C low altitude, W20 = 7.7 m/s) |
//! | `payload` | mass +30 % (the inner loop keeps the nominal mass) |
//! | `motor-fault` | motor 1 (front-left) at 75 % efficiency |
//! | `battery-sag` | thrust coefficient decaying linearly by 15 % over 20 s |
//! | `sensor-degradation` | position noise ×5 and a bias growing at (1.0, −0.5, 0) cm/s |

use crate::attitude::Vehicle;
use crate::plant::{ThrustSag, Vec3};
use crate::sensors::Degradation;
use crate::wind::{DrydenParams, Gust};

use infotwin::traits::Plant;

/// Fault onset of every faulted scenario, s.
pub const DEFAULT_FAULT_TIME_S: f64 = 20.0;

/// Reference position, velocity and acceleration (world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefPoint {
    /// Position, m.
    pub p: Vec3,
    /// Velocity, m/s.
    pub v: Vec3,
    /// Acceleration (gravity excluded), m/s² — the feed-forward `u_ref`.
    pub a: Vec3,
}

/// Lemniscate of Gerono `x = A sin s, y = b sin 2s` around `center`, with the phase `s(t)`
/// spun up smoothly (`ṡ` rises from 0 to `ω = 2π/period` along a smoothstep over `ramp_s`), so
/// position, velocity and acceleration are continuous and start at rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Figure8 {
    /// Centre (and start point), m.
    pub center: Vec3,
    /// Half length along x, `A`, m.
    pub half_length_m: f64,
    /// Half width along y, `b`, m.
    pub half_width_m: f64,
    /// Time per lap at full speed, s.
    pub period_s: f64,
    /// Spin-up time, s.
    pub ramp_s: f64,
}

impl Default for Figure8 {
    fn default() -> Self {
        Self {
            center: [0.0, 0.0, 2.0],
            half_length_m: 3.0,
            half_width_m: 1.5,
            period_s: 12.0,
            ramp_s: 4.0,
        }
    }
}

impl Figure8 {
    fn omega(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.period_s
    }

    /// Peak speed once spun up, m/s.
    pub fn peak_speed(&self) -> f64 {
        let (a, b) = (self.half_length_m, self.half_width_m);
        self.omega() * (a * a + 4.0 * b * b).sqrt()
    }

    /// Phase and its first two derivatives at `t_s`.
    fn phase(&self, t_s: f64) -> (f64, f64, f64) {
        let w = self.omega();
        let tr = self.ramp_s;
        if t_s <= 0.0 {
            (0.0, 0.0, 0.0)
        } else if tr > 0.0 && t_s < tr {
            let u = t_s / tr;
            let s = w * tr * (u * u * u - 0.5 * u * u * u * u);
            let sd = w * (3.0 * u * u - 2.0 * u * u * u);
            let sdd = w * (6.0 * u - 6.0 * u * u) / tr;
            (s, sd, sdd)
        } else {
            (w * (0.5 * tr.max(0.0) + t_s - tr.max(0.0)), w, 0.0)
        }
    }

    /// The reference at `t_s`.
    pub fn sample(&self, t_s: f64) -> RefPoint {
        let (s, sd, sdd) = self.phase(t_s);
        let (a, b) = (self.half_length_m, self.half_width_m);
        let (s1, c1) = s.sin_cos();
        let (s2, c2) = (2.0 * s).sin_cos();
        let c = self.center;
        RefPoint {
            p: [c[0] + a * s1, c[1] + b * s2, c[2]],
            v: [a * c1 * sd, 2.0 * b * c2 * sd, 0.0],
            a: [
                -a * s1 * sd * sd + a * c1 * sdd,
                -4.0 * b * s2 * sd * sd + 2.0 * b * c2 * sdd,
                0.0,
            ],
        }
    }
}

/// The flight scenarios.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scenario {
    /// No fault, calm air.
    Nominal,
    /// A discrete `1 − cos` gust.
    WindGust,
    /// Mean wind plus Dryden turbulence from the fault time.
    Turbulence,
    /// Payload: mass +30 %.
    Payload,
    /// One motor at 75 % efficiency.
    MotorFault,
    /// Thrust coefficient decaying by 15 % over 20 s.
    BatterySag,
    /// Position noise ×5 and a slow position bias.
    SensorDegradation,
}

const ALL: [Scenario; 7] = [
    Scenario::Nominal,
    Scenario::WindGust,
    Scenario::Turbulence,
    Scenario::Payload,
    Scenario::MotorFault,
    Scenario::BatterySag,
    Scenario::SensorDegradation,
];

impl Scenario {
    /// Every scenario, nominal first.
    pub fn all() -> &'static [Scenario] {
        &ALL
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Nominal => "nominal",
            Self::WindGust => "wind-gust",
            Self::Turbulence => "turbulence",
            Self::Payload => "payload",
            Self::MotorFault => "motor-fault",
            Self::BatterySag => "battery-sag",
            Self::SensorDegradation => "sensor-degradation",
        }
    }

    /// The scenario of a command-line name.
    pub fn from_name(name: &str) -> Option<Self> {
        ALL.iter().copied().find(|s| s.name() == name)
    }

    /// One line on what happens.
    pub fn description(self) -> &'static str {
        match self {
            Self::Nominal => "no fault, calm air",
            Self::WindGust => "1-cos gust, peak (8, 5, -1.5) m/s over 3 s",
            Self::Turbulence => "mean wind 4 m/s + light Dryden turbulence (W20 = 7.7 m/s)",
            Self::Payload => "mass +30 % (inner loop keeps the nominal mass)",
            Self::MotorFault => "motor 1 at 75 % efficiency",
            Self::BatterySag => "thrust coefficient -15 % over 20 s",
            Self::SensorDegradation => "position noise x5 and a 1.1 cm/s bias ramp",
        }
    }

    /// Fault onset, s (`None` for `nominal`).
    pub fn fault_time_s(self) -> Option<f64> {
        match self {
            Self::Nominal => None,
            _ => Some(DEFAULT_FAULT_TIME_S),
        }
    }

    /// The reference trajectory.
    pub fn reference(self) -> Figure8 {
        Figure8::default()
    }

    /// Applies the fault if `t_s` is at or past the fault time. Idempotent: call it every cycle;
    /// returns `true` on the call that switched the fault on.
    pub fn apply(self, t_s: f64, vehicle: &mut Vehicle) -> bool {
        match self.fault_time_s() {
            Some(tf) => self.apply_with_fault_time(t_s, tf, vehicle),
            None => false,
        }
    }

    /// [`apply`](Self::apply) with another fault time.
    pub fn apply_with_fault_time(self, t_s: f64, fault_time_s: f64, vehicle: &mut Vehicle) -> bool {
        self.apply_scaled(t_s, fault_time_s, 1.0, vehicle)
    }

    /// [`apply_with_fault_time`](Self::apply_with_fault_time) with the fault's magnitude scaled
    /// by `severity` (1 = the scenario as described; ½ and ¼ for the validation study's weaker
    /// faults): gust amplitude, mean wind and turbulence intensity, extra mass, lost motor
    /// efficiency, thrust lost to the sag, extra position noise and bias rate all scale.
    pub fn apply_scaled(
        self,
        t_s: f64,
        fault_time_s: f64,
        severity: f64,
        vehicle: &mut Vehicle,
    ) -> bool {
        let sv = severity;
        if self == Self::Nominal || t_s < fault_time_s {
            return false;
        }
        let now = vehicle.time_s();
        match self {
            Self::Nominal => false,
            Self::WindGust => {
                if !vehicle.wind().gusts().is_empty() {
                    return false;
                }
                vehicle.wind_mut().add_gust(Gust {
                    amplitude: [8.0 * sv, 5.0 * sv, -1.5 * sv],
                    start_s: now,
                    duration_s: 3.0,
                });
                true
            }
            Self::Turbulence => {
                if vehicle.wind().turbulence().is_some() {
                    return false;
                }
                let dir = 30f64.to_radians();
                let w = vehicle.wind_mut();
                w.set_mean([4.0 * sv * dir.cos(), 4.0 * sv * dir.sin(), 0.0]);
                // V: mean wind plus a typical flight speed through the frozen field
                w.set_turbulence(Some(DrydenParams::low_altitude(
                    2.0,
                    7.7 * sv,
                    1.0 + 4.0 * sv,
                )));
                true
            }
            Self::Payload => {
                let f = vehicle.quadrotor_mut().faults_mut();
                let m = 1.0 + 0.3 * sv;
                let first = f.mass_scale != m;
                f.mass_scale = m;
                first
            }
            Self::MotorFault => {
                let f = vehicle.quadrotor_mut().faults_mut();
                let e = 1.0 - 0.25 * sv;
                let first = f.motor_efficiency[0] != e;
                f.motor_efficiency[0] = e;
                first
            }
            Self::BatterySag => {
                let f = vehicle.quadrotor_mut().faults_mut();
                if f.thrust_sag.is_some() {
                    return false;
                }
                f.thrust_sag = Some(ThrustSag {
                    start_s: now,
                    ramp_s: 20.0,
                    final_scale: 1.0 - 0.15 * sv,
                });
                true
            }
            Self::SensorDegradation => {
                if vehicle.sensors().degradation().is_some() {
                    return false;
                }
                vehicle.sensors_mut().set_degradation(Some(Degradation {
                    start_s: now,
                    position_noise_factor: 1.0 + 4.0 * sv,
                    bias_rate_m_s: [0.01 * sv, -0.005 * sv, 0.0],
                }));
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attitude::VehicleConfig;

    #[test]
    fn names_round_trip() {
        assert_eq!(Scenario::all().len(), 7);
        for &s in Scenario::all() {
            assert_eq!(Scenario::from_name(s.name()), Some(s));
        }
        assert_eq!(Scenario::from_name("nope"), None);
        assert_eq!(Scenario::Nominal.fault_time_s(), None);
        assert_eq!(Scenario::Payload.fault_time_s(), Some(20.0));
    }

    #[test]
    fn figure8_derivatives_are_consistent() {
        let r = Figure8::default();
        let s = r.peak_speed();
        assert!((1.5..=3.0).contains(&s), "peak speed {s}");
        let p0 = r.sample(0.0);
        assert_eq!(p0.p, [0.0, 0.0, 2.0]);
        assert_eq!(p0.v, [0.0; 3]);
        let h = 1e-5;
        let mut vmax: f64 = 0.0;
        for i in 0..600 {
            let t = 0.05 + i as f64 * 0.05;
            let (a, b, c) = (r.sample(t - h), r.sample(t), r.sample(t + h));
            for k in 0..3 {
                let v_fd = (c.p[k] - a.p[k]) / (2.0 * h);
                let a_fd = (c.v[k] - a.v[k]) / (2.0 * h);
                assert!((v_fd - b.v[k]).abs() < 1e-6, "v t {t} k {k}");
                assert!((a_fd - b.a[k]).abs() < 1e-5, "a t {t} k {k}");
            }
            vmax = vmax.max((b.v[0].powi(2) + b.v[1].powi(2)).sqrt());
        }
        assert!((vmax - s).abs() < 0.01);
    }

    #[test]
    fn faults_apply_once_at_the_fault_time() {
        for &s in Scenario::all() {
            let mut veh = Vehicle::new(VehicleConfig::default(), [0.0, 0.0, 2.0], 1);
            assert!(!s.apply(10.0, &mut veh));
            let first = s.apply(20.0, &mut veh);
            assert_eq!(first, s != Scenario::Nominal, "{}", s.name());
            assert!(!s.apply(20.02, &mut veh));
        }
        let mut veh = Vehicle::new(VehicleConfig::default(), [0.0, 0.0, 2.0], 1);
        Scenario::Payload.apply(20.0, &mut veh);
        assert_eq!(veh.quadrotor().faults().mass_scale, 1.3);
    }
}
