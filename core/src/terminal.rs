//! A terminal linear-feedback controller with a switching region: the LQR catch
//! the paper uses once the pendubot or acrobot is near upright (Sec. III-B).

use crate::config::finite;
use crate::error::ConfigError;
use crate::model::{Matrix, Vector};

/// u = −K e, with e the wrapped tracking error, used while the state is inside
/// a box region around the reference.
///
/// The controller engages when every |eᵢ| ≤ `enter[i]` and stays engaged until
/// some |eᵢ| > `exit[i]` (hysteresis; `exit = ∞` latches it on).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TerminalController<const N: usize, const M: usize> {
    /// The gain K.
    pub gain: Matrix<M, N>,
    /// Entry thresholds on |eᵢ| (∞ for components that do not matter).
    pub enter: Vector<N>,
    /// Exit thresholds on |eᵢ| (≥ `enter`).
    pub exit: Vector<N>,
}

impl<const N: usize, const M: usize> TerminalController<N, M> {
    /// Whether the error `e` is inside the region given by `thresholds`.
    #[inline]
    pub fn inside(thresholds: &Vector<N>, e: &Vector<N>) -> bool {
        e.iter().zip(thresholds.iter()).all(|(e, t)| e.abs() <= *t)
    }

    /// The feedback −K e (before saturation).
    #[inline]
    pub fn control(&self, e: &Vector<N>) -> Vector<M> {
        -(self.gain * e)
    }

    /// Checks the gain is finite and the thresholds are ordered.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for v in self.gain.iter() {
            finite("terminal.gain", *v)?;
        }
        for i in 0..N {
            let (a, b) = (self.enter[i], self.exit[i]);
            if a.is_nan() || b.is_nan() || a < 0.0 {
                return Err(ConfigError::OutOfRange {
                    field: "terminal.enter",
                    value: a,
                    expected: "thresholds >= 0 (use infinity for free components)",
                });
            }
            if b < a {
                return Err(ConfigError::OutOfRange {
                    field: "terminal.exit",
                    value: b,
                    expected: "exit >= enter",
                });
            }
        }
        Ok(())
    }
}
