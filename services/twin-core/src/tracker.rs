//! The health tracker: each ended throw turned into what the monitor judges, live
//! evidence (stuck sensors, tripped drives) as it changes, and the health that
//! results.

use repoint_estimator::health::{BearerThrow, HealthParams, ThrowMetrics};
use repoint_estimator::{Channel, Health, Monitor, SwitchEstimator};

use crate::throws::Ended;

/// Bins of cam travel an obstruction's mean excess torque needs samples in.
const EXCESS_MIN_SAMPLES: u32 = 20;

pub struct HealthTracker {
    pub monitor: Monitor,
    stuck: Vec<[bool; 3]>,
    tripped: Vec<bool>,
    health: Health,
}

impl HealthTracker {
    /// For bearers whose definition gives these temperature coefficients of
    /// friction, 1/K.
    pub fn new(params: HealthParams, friction_prior_per_k: Vec<f64>) -> Self {
        let bearers = friction_prior_per_k.len();
        let monitor = Monitor::new(params, friction_prior_per_k);
        Self {
            health: monitor.health(bearers),
            monitor,
            stuck: vec![[false; 3]; bearers],
            tripped: vec![false; bearers],
        }
    }

    pub fn health(&self) -> &Health {
        &self.health
    }

    /// Take the live evidence: stuck channels from the estimator, drives the
    /// switch reports tripped. True if health changed.
    pub fn watch(&mut self, estimator: &SwitchEstimator, tripped: &[bool]) -> bool {
        let mut changed = tripped != self.tripped.as_slice();
        for (b, flags) in self.stuck.iter_mut().enumerate() {
            let now = [Channel::Current, Channel::MotorSpeed, Channel::CamAngle].map(|c| estimator.bearer(b).stuck(c));
            if now != *flags {
                *flags = now;
                changed = true;
            }
        }
        if changed {
            self.tripped = tripped.to_vec();
            self.refresh_live();
        }
        changed
    }

    fn refresh_live(&mut self) {
        self.monitor.live(&self.stuck, &self.tripped);
        self.health = self.monitor.health(self.stuck.len());
    }

    /// A throw ended: judge what it showed. False where the model did not load
    /// the bearers as they carried (a drive found off unreported, or one presumed
    /// off seen carrying): what it taught the friction and rail-load filters is
    /// undone, and its estimates are not to be fed back.
    pub fn judge(&mut self, e: &Ended, estimator: &mut SwitchEstimator) -> bool {
        let stats = estimator.throw_ended();
        let estimates = estimator.estimates();
        let steps = e.throw.steps.max(e.nominal_steps).max(1) as f64;
        let supply = stats
            .iter()
            .find(|s| s.supply_samples > 0)
            .map_or(0.0, |s| s.supply_sum_v / f64::from(s.supply_samples));
        let bearers = stats
            .iter()
            .zip(&estimates)
            .enumerate()
            .map(|(b, (st, est))| BearerThrow {
                working: !e.throw.out_of_service.get(b).copied().unwrap_or(false),
                presumed_off: e.throw.presumed_off.get(b).copied().unwrap_or(false),
                friction_factor: est.friction_factor,
                load_factor: est.load_factor,
                resistance_factor: est.resistance_factor,
                flank_gap_m: st.flank_gap_m,
                excess_peak: st.peak_excess(EXCESS_MIN_SAMPLES),
                idle_fraction: st.idle_fraction(steps),
                missing_fraction: e.missing_fraction(b),
                gear_temperature_c: if st.steps > 0 {
                    st.gear_temperature_sum_c / f64::from(st.steps)
                } else {
                    repoint_plant::units::REFERENCE_TEMPERATURE_C
                },
                motor_constant_factor: est.motor_constant_factor,
                motor_constant_factor_sigma: est.motor_constant_factor_sigma,
                resistance_factor_sigma: est.resistance_factor_sigma,
                load_factor_sigma: est.load_factor_sigma,
                current_offset_a: est.current_offset_a,
            })
            .collect();
        let kept = self.monitor.on_throw(ThrowMetrics {
            direction: e.throw.direction,
            outcome: e.outcome,
            from_start: e.throw.from_start,
            supply_v: supply,
            bearers,
        });
        self.health = self.monitor.health(self.stuck.len());
        if !kept {
            estimator.forget_throw_mechanics();
        }
        kept
    }

    /// Maintenance was recorded: the baseline is learnt again.
    pub fn maintenance(&mut self) {
        self.monitor.maintenance();
        self.refresh_live();
    }

    /// Resume a checkpoint's monitor under the configuration's thresholds.
    pub fn restore(&mut self, mut monitor: Monitor) {
        monitor.set_params(self.monitor.params.clone());
        monitor.set_friction_prior(self.monitor.friction_prior_per_k().to_vec());
        self.monitor = monitor;
        self.refresh_live();
    }
}
