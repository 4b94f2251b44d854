use alloc::boxed::Box;

use crate::traits::Parameter;

/// One scalar equation `y = θ·φ`, linear in an unknown model parameter `θ`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Equation {
    /// The regressor `φ`.
    pub phi: f64,
    /// The observation `y`.
    pub y: f64,
}

/// Turns one control-cycle transition into equations linear in one model parameter, for
/// [`ReidentificationPolicy`](super::ReidentificationPolicy).
///
/// For a velocity with linear drag, `v⁺ = v + Ts·(u − (c/m)·v)`, the drag coefficient `c`
/// enters linearly: `v⁺ − v − Ts·u = c·(−Ts·v/m)`, so `φ = −Ts·v/m`, `y = v⁺ − v − Ts·u`
/// (one equation per velocity axis):
///
/// ```
/// use infotwin::adapt::{Equation, Regressor};
/// use infotwin::traits::Parameter;
///
/// /// State `[v]`, action `[u]` (specific force), `v⁺ = v + Ts·(u − (c/m)·v)`.
/// struct Drag { ts_s: f64, mass_kg: f64 }
///
/// impl Regressor for Drag {
///     fn parameter(&self) -> Parameter { Parameter::DragCoefficient }
///     fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
///         if let (Some(&v), Some(&u), Some(&v_next)) = (x.first(), u.first(), x_next.first()) {
///             sink(Equation { phi: -self.ts_s * v / self.mass_kg, y: v_next - v - self.ts_s * u });
///         }
///     }
/// }
///
/// let drag = Drag { ts_s: 0.1, mass_kg: 2.0 };
/// let mut got = Vec::new();
/// // c = 0.4: v⁺ = 1 + 0.1·(0.5 − 0.2·1) = 1.03
/// drag.equations(&[1.0], &[0.5], &[1.03], &mut |e| got.push(e));
/// assert_eq!(got.len(), 1);
/// assert!((got[0].y / got[0].phi - 0.4).abs() < 1e-12);
/// ```
///
/// Object safe. A regressor that reads a parameter the twin also adapts (above, `Ts`) must be
/// kept in step with it by its owner.
pub trait Regressor {
    /// The model parameter `θ` the equations are linear in (the one the policy proposes).
    fn parameter(&self) -> Parameter;

    /// Passes zero or more equations for the transition (`estimate`, `action`) →
    /// `next_estimate` to `sink`. Slices may have any length; a regressor that cannot use
    /// them passes nothing. Non-finite equations are discarded by the caller.
    fn equations(
        &self,
        estimate: &[f64],
        action: &[f64],
        next_estimate: &[f64],
        sink: &mut dyn FnMut(Equation),
    );
}

impl<R: Regressor + ?Sized> Regressor for Box<R> {
    fn parameter(&self) -> Parameter {
        (**self).parameter()
    }

    fn equations(&self, x: &[f64], u: &[f64], x_next: &[f64], sink: &mut dyn FnMut(Equation)) {
        (**self).equations(x, u, x_next, sink);
    }
}
