//! Adam optimiser over a flat parameter vector, with `torch.optim.Adam` semantics.

use super::error::{NnError, first_non_finite};
use serde::{Deserialize, Serialize};

/// Adam settings shared by every optimiser in the system.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamSettings {
    /// First-moment decay β₁. Default `0.9`.
    pub beta1: f64,
    /// Second-moment decay β₂. Default `0.999`.
    pub beta2: f64,
    /// Denominator ε. Default `1e-5` (the MAPPO reference implementation's value).
    pub eps: f64,
}

impl Default for AdamSettings {
    fn default() -> Self {
        AdamSettings {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        }
    }
}

/// Adam hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate. Default `1e-4`.
    pub lr: f32,
    /// First-moment decay β₁. Default `0.9`.
    pub beta1: f32,
    /// Second-moment decay β₂. Default `0.999`.
    pub beta2: f32,
    /// Denominator ε, added after the square root. Default `1e-5`.
    pub eps: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        }
    }
}

impl AdamConfig {
    /// From a learning rate and the (validated) Adam section of a run config.
    pub fn from_settings(lr: f64, settings: &AdamSettings) -> Self {
        AdamConfig {
            lr: lr as f32,
            beta1: settings.beta1 as f32,
            beta2: settings.beta2 as f32,
            eps: settings.eps as f32,
        }
    }
}

impl From<(f64, &AdamSettings)> for AdamConfig {
    fn from((lr, settings): (f64, &AdamSettings)) -> Self {
        AdamConfig::from_settings(lr, settings)
    }
}

/// Adam with bias correction, torch.optim.Adam semantics (eps added after sqrt of bias-corrected v).
///
/// Per step `t` (from 1): `m ← β₁m + (1-β₁)g`, `v ← β₂v + (1-β₂)g²`,
/// `p ← p - lr · (m / (1-β₁ᵗ)) / (sqrt(v / (1-β₂ᵗ)) + ε)`.
///
/// Deserialising validates the state like [`Adam::from_state`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "AdamFields")]
pub struct Adam {
    m: Vec<f32>,
    v: Vec<f32>,
    t: u64,
    config: AdamConfig,
}

/// The serialised fields of [`Adam`], checked by [`Adam::from_state`] before use.
#[derive(Deserialize)]
struct AdamFields {
    m: Vec<f32>,
    v: Vec<f32>,
    t: u64,
    config: AdamConfig,
}

impl TryFrom<AdamFields> for Adam {
    type Error = NnError;

    fn try_from(f: AdamFields) -> Result<Self, NnError> {
        Adam::from_state(f.config, f.m, f.v, f.t)
    }
}

impl Adam {
    /// Fresh optimiser state (zero moments, step 0) for `num_params` parameters.
    pub fn new(num_params: usize, config: AdamConfig) -> Self {
        Adam {
            m: vec![0.0; num_params],
            v: vec![0.0; num_params],
            t: 0,
            config,
        }
    }

    /// Restores a checkpointed state: the moments must have equal lengths, be finite, and `v ≥ 0`.
    pub fn from_state(
        config: AdamConfig,
        m: Vec<f32>,
        v: Vec<f32>,
        t: u64,
    ) -> Result<Self, NnError> {
        if m.len() != v.len() {
            return Err(NnError::ParamLength {
                expected: m.len(),
                got: v.len(),
            });
        }
        if let Some(index) = first_non_finite(&m).or_else(|| first_non_finite(&v)) {
            return Err(NnError::NonFinite { index });
        }
        if let Some(index) = v.iter().position(|&x| x < 0.0) {
            return Err(NnError::NegativeSecondMoment { index });
        }
        Ok(Adam { m, v, t, config })
    }

    /// One update of `params` with `grads`.
    ///
    /// # Panics
    /// If `params` or `grads` do not have the optimiser's length.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        assert_eq!(params.len(), self.m.len(), "adam step: params length");
        assert_eq!(grads.len(), self.m.len(), "adam step: grads length");
        self.t += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
        } = self.config;
        // Bias corrections in f64: β^t for large t underflows gracefully and stays accurate.
        let t = self.t.min(i32::MAX as u64) as i32;
        let correction1 = 1.0 - f64::from(beta1).powi(t);
        let correction2 = 1.0 - f64::from(beta2).powi(t);
        let step_size = (f64::from(lr) / correction1) as f32;
        let inv_sqrt_correction2 = (1.0 / correction2.sqrt()) as f32;
        for (((p, &g), m), v) in params
            .iter_mut()
            .zip(grads)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = beta1 * *m + (1.0 - beta1) * g;
            *v = beta2 * *v + (1.0 - beta2) * g * g;
            let denom = v.sqrt() * inv_sqrt_correction2 + eps;
            *p -= step_size * *m / denom;
        }
    }

    /// Changes the learning rate (for schedules); moments are kept.
    pub fn set_lr(&mut self, lr: f32) {
        self.config.lr = lr;
    }

    /// The hyperparameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Number of parameters this state is for.
    pub fn num_params(&self) -> usize {
        self.m.len()
    }

    /// First moments `m`, second moments `v` and the step count `t`, for checkpointing.
    pub fn state(&self) -> (&[f32], &[f32], u64) {
        (&self.m, &self.v, self.t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values: torch.optim.Adam's update written out in plain Python (float64), run with
    // `python3` on the three parameters and gradient sequence below.
    //
    //   import math
    //   lr, b1, b2, eps = 1e-2, 0.9, 0.999, 1e-5
    //   p = [0.5, -1.0, 2.0]; m = [0.0]*3; v = [0.0]*3
    //   grads = [[0.1, -0.2, 0.0], [0.3, 0.1, -1e-3], [-0.5, 0.05, 2.0]]
    //   for t, g in enumerate(grads, 1):
    //       for i in range(3):
    //           m[i] = b1*m[i] + (1-b1)*g[i]; v[i] = b2*v[i] + (1-b2)*g[i]**2
    //           denom = math.sqrt(v[i]) / math.sqrt(1 - b2**t) + eps
    //           p[i] -= lr / (1 - b1**t) * m[i] / denom
    //       print(t, p)
    const EXPECTED: [[f64; 3]; 3] = [
        [0.49000099990001, -0.9900004999750013, 2.0],
        [0.4808235990539484, -0.9873372980393607, 2.0073376245004915],
        [0.48243269499670954, -0.9867234558301395, 2.0009524192349093],
    ];

    #[test]
    fn three_steps_match_the_torch_formula() {
        let config = AdamConfig {
            lr: 1e-2,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        };
        let mut adam = Adam::new(3, config);
        let mut p = [0.5_f32, -1.0, 2.0];
        let grads = [[0.1_f32, -0.2, 0.0], [0.3, 0.1, -1e-3], [-0.5, 0.05, 2.0]];
        for (g, expected) in grads.iter().zip(EXPECTED) {
            adam.step(&mut p, g);
            for (got, want) in p.iter().zip(expected) {
                assert!(
                    (f64::from(*got) - want).abs() < 2e-6,
                    "got {got}, want {want}"
                );
            }
        }
        assert_eq!(adam.state().2, 3);
    }

    #[test]
    fn state_round_trip_continues_identically_and_bad_state_is_rejected() {
        let mut a = Adam::new(2, AdamConfig::default());
        let mut p = [1.0_f32, 2.0];
        a.step(&mut p, &[0.5, -0.5]);
        let (m, v, t) = a.state();
        let mut b = Adam::from_state(*a.config(), m.to_vec(), v.to_vec(), t).unwrap();
        let mut q = p;
        a.step(&mut p, &[0.1, 0.2]);
        b.step(&mut q, &[0.1, 0.2]);
        assert_eq!(p, q);
        assert_eq!(a, b);

        let cfg = AdamConfig::default();
        assert_eq!(
            Adam::from_state(cfg, vec![0.0; 2], vec![0.0; 3], 1),
            Err(NnError::ParamLength {
                expected: 2,
                got: 3
            })
        );
        assert_eq!(
            Adam::from_state(cfg, vec![0.0, f32::NAN], vec![0.0; 2], 1),
            Err(NnError::NonFinite { index: 1 })
        );
        assert_eq!(
            Adam::from_state(cfg, vec![0.0; 2], vec![-1.0, 0.0], 1),
            Err(NnError::NegativeSecondMoment { index: 0 })
        );
    }

    #[test]
    fn serde_round_trip_validates_the_state() {
        let mut a = Adam::new(2, AdamConfig::default());
        a.step(&mut [1.0, 2.0], &[0.5, -0.5]);
        let json = serde_json::to_string(&a).unwrap();
        assert_eq!(serde_json::from_str::<Adam>(&json).unwrap(), a);
        let bad = json.replacen("\"v\":[", "\"v\":[1.0,", 1);
        let err = serde_json::from_str::<Adam>(&bad).unwrap_err().to_string();
        assert!(err.contains("wrong parameter vector length"), "{err}");
    }

    #[test]
    fn config_from_settings_and_set_lr() {
        let settings = AdamSettings::default();
        let c = AdamConfig::from((3e-4, &settings));
        assert_eq!(
            c,
            AdamConfig {
                lr: 3e-4,
                ..AdamConfig::default()
            }
        );
        let mut a = Adam::new(1, c);
        a.set_lr(1e-3);
        assert_eq!(a.config().lr, 1e-3);
    }
}
