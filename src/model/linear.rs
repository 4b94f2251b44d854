use super::dense::{area, check_dims_nonzero, check_vec, mat_vec, mat_vec_add, to_mat};
use super::expm::expm_mat;
use super::ModelError;
use faer::Mat;

/// A discrete-time linear model `x⁺ = A x + B u + d` with sampling time `Ts`.
///
/// Matrices are row-major: `A` is `nx × nx`, `B` is `nx × nu`; the affine term `d` (`nx`
/// values, zero unless given) carries known constant effects such as gravity.
///
/// # Example
/// ```
/// use infotwin::model::LinearModel;
/// // double integrator, Ts = 0.1 s
/// let m = LinearModel::new(2, 1, &[1.0, 0.1, 0.0, 1.0], &[0.005, 0.1], 0.1)?;
/// let mut x1 = [0.0; 2];
/// m.step(&[1.0, 0.0], &[1.0], &mut x1);
/// assert_eq!(x1, [1.005, 0.1]);
/// # Ok::<(), infotwin::model::ModelError>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct LinearModel {
    nx: usize,
    nu: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    d: Vec<f64>,
    ts: f64,
}

fn check_ts(ts: f64) -> Result<(), ModelError> {
    if ts.is_finite() && ts > 0.0 {
        Ok(())
    } else {
        Err(ModelError::InvalidSamplingTime(ts))
    }
}

impl LinearModel {
    /// A model with state dimension `nx`, input dimension `nu`, row-major `a` (`nx·nx`
    /// values) and `b` (`nx·nu` values), and sampling time `ts_s` in seconds.
    ///
    /// # Errors
    /// [`ModelError::EmptyDimension`], [`ModelError::DimensionMismatch`],
    /// [`ModelError::NonFinite`] or [`ModelError::InvalidSamplingTime`].
    pub fn new(nx: usize, nu: usize, a: &[f64], b: &[f64], ts_s: f64) -> Result<Self, ModelError> {
        check_dims_nonzero(nx, nu)?;
        check_vec("A", a, area("A", nx, nx)?)?;
        check_vec("B", b, area("B", nx, nu)?)?;
        check_ts(ts_s)?;
        Ok(Self {
            nx,
            nu,
            a: a.to_vec(),
            b: b.to_vec(),
            d: vec![0.0; nx],
            ts: ts_s,
        })
    }

    /// The same model with the affine term `d` (`nx` values).
    ///
    /// # Errors
    /// [`ModelError::DimensionMismatch`] or [`ModelError::NonFinite`].
    pub fn with_affine(mut self, d: &[f64]) -> Result<Self, ModelError> {
        check_vec("d", d, self.nx)?;
        self.d.copy_from_slice(d);
        Ok(self)
    }

    /// The same model with `B` scaled by `gain` (an actuator delivering `gain` times its
    /// command). Under a zero-order hold this is exact: scaling the continuous `Bc` scales
    /// the discrete `B` alike.
    ///
    /// # Errors
    /// [`ModelError::InvalidSetting`] when `gain` is not finite; [`ModelError::NonFinite`]
    /// when the scaled `B` overflows.
    pub fn with_input_gain(mut self, gain: f64) -> Result<Self, ModelError> {
        if !gain.is_finite() {
            return Err(ModelError::InvalidSetting {
                what: "input gain",
                value: gain,
                reason: "must be finite",
            });
        }
        self.b.iter_mut().for_each(|v| *v *= gain);
        check_vec("B (scaled)", &self.b, self.b.len())?;
        Ok(self)
    }

    /// State dimension `nx`.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Input dimension `nu`.
    pub fn nu(&self) -> usize {
        self.nu
    }

    /// `A`, row-major `nx × nx`.
    pub fn a(&self) -> &[f64] {
        &self.a
    }

    /// `B`, row-major `nx × nu`.
    pub fn b(&self) -> &[f64] {
        &self.b
    }

    /// The affine term `d` (`nx` values; zeros when none was given).
    pub fn d(&self) -> &[f64] {
        &self.d
    }

    /// Sampling time `Ts`, in seconds.
    pub fn sampling_time_s(&self) -> f64 {
        self.ts
    }

    /// Writes `A x + B u + d` into `next`. Allocation-free.
    ///
    /// Slices shorter than `nx` / `nu` / `nx` are a caller bug; only the overlapping part
    /// is used (no panic).
    pub fn step(&self, x: &[f64], u: &[f64], next: &mut [f64]) {
        let (nx, nu) = (self.nx, self.nu);
        if x.len() < nx || u.len() < nu || next.len() < nx {
            return;
        }
        mat_vec(&mut next[..nx], &self.a, &x[..nx], nx, nx);
        mat_vec_add(&mut next[..nx], &self.b, &u[..nu], nx, nu);
        for (n, d) in next[..nx].iter_mut().zip(&self.d) {
            *n += d;
        }
    }
}

/// A continuous-time linear model `ẋ = (Ac0 + c·E) x + Bc u + cc`, discretised exactly
/// under a zero-order hold on `u` by [`discretize`](ContinuousModel::discretize).
///
/// `E` is an optional *drag sensitivity*: the state matrix depends affinely on a scalar drag
/// coefficient `c` ([`Parameter::DragCoefficient`](crate::traits::Parameter)), so that a
/// controller can re-discretise when the twin adjusts `c`. Without `E`, `c` has no effect.
/// The affine term `cc` (zero unless given) is held constant over a sampling period like
/// the input.
///
/// # Example
/// ```
/// use infotwin::model::ContinuousModel;
/// // ṗ = v, v̇ = −c·v + u
/// let cm = ContinuousModel::new(2, 1, &[0.0, 1.0, 0.0, 0.0], &[0.0, 1.0])?
///     .with_drag_sensitivity(&[0.0, 0.0, 0.0, -1.0], 0.5)?;
/// let m = cm.discretize(0.1)?;
/// assert!((m.a()[3] - (-0.05_f64).exp()).abs() < 1e-14);
/// # Ok::<(), infotwin::model::ModelError>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuousModel {
    nx: usize,
    nu: usize,
    ac0: Vec<f64>,
    bc: Vec<f64>,
    cc: Vec<f64>,
    e: Option<Vec<f64>>,
    drag: f64,
}

impl ContinuousModel {
    /// A model with row-major `ac` (`nx·nx` values) and `bc` (`nx·nu` values).
    ///
    /// # Errors
    /// [`ModelError::EmptyDimension`], [`ModelError::DimensionMismatch`] or
    /// [`ModelError::NonFinite`].
    pub fn new(nx: usize, nu: usize, ac: &[f64], bc: &[f64]) -> Result<Self, ModelError> {
        check_dims_nonzero(nx, nu)?;
        check_vec("Ac", ac, area("Ac", nx, nx)?)?;
        check_vec("Bc", bc, area("Bc", nx, nu)?)?;
        // the augmented exponential of `discretize` is (nx + nu + 1)²
        let aug = nx.checked_add(nu).and_then(|n| n.checked_add(1)).ok_or(
            ModelError::DimensionTooLarge {
                what: "[Ac Bc c]",
                rows: nx,
                cols: nu,
            },
        )?;
        area("[Ac Bc c]", aug, aug)?;
        Ok(Self {
            nx,
            nu,
            ac0: ac.to_vec(),
            bc: bc.to_vec(),
            cc: vec![0.0; nx],
            e: None,
            drag: 0.0,
        })
    }

    /// The same model with the continuous affine term `cc` (`nx` values, e.g. gravity).
    ///
    /// # Errors
    /// [`ModelError::DimensionMismatch`] or [`ModelError::NonFinite`].
    pub fn with_affine(mut self, cc: &[f64]) -> Result<Self, ModelError> {
        check_vec("c", cc, self.nx)?;
        self.cc.copy_from_slice(cc);
        Ok(self)
    }

    /// The same model with drag sensitivity `E` (row-major `nx·nx`) and drag coefficient
    /// `drag`, so that `Ac = Ac0 + drag·E`.
    ///
    /// # Errors
    /// [`ModelError::DimensionMismatch`] or [`ModelError::NonFinite`].
    pub fn with_drag_sensitivity(mut self, e: &[f64], drag: f64) -> Result<Self, ModelError> {
        check_vec("E", e, self.nx * self.nx)?;
        check_vec("drag coefficient", &[drag], 1)?;
        self.e = Some(e.to_vec());
        self.drag = drag;
        Ok(self)
    }

    /// The same model with drag coefficient `drag`.
    ///
    /// # Errors
    /// [`ModelError::NonFinite`].
    pub fn with_drag(mut self, drag: f64) -> Result<Self, ModelError> {
        check_vec("drag coefficient", &[drag], 1)?;
        self.drag = drag;
        Ok(self)
    }

    /// State dimension `nx`.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Input dimension `nu`.
    pub fn nu(&self) -> usize {
        self.nu
    }

    /// Whether the model carries a drag sensitivity `E`.
    pub fn has_drag_sensitivity(&self) -> bool {
        self.e.is_some()
    }

    /// Current drag coefficient `c` (0 unless set).
    pub fn drag(&self) -> f64 {
        self.drag
    }

    /// `Ac = Ac0 + c·E` at the current drag coefficient, row-major.
    pub fn state_matrix(&self) -> Vec<f64> {
        match &self.e {
            None => self.ac0.clone(),
            Some(e) => self
                .ac0
                .iter()
                .zip(e)
                .map(|(a, e)| a + self.drag * e)
                .collect(),
        }
    }

    /// `Bc`, row-major `nx × nu`.
    pub fn input_matrix(&self) -> &[f64] {
        &self.bc
    }

    /// The continuous affine term `cc`.
    pub fn affine(&self) -> &[f64] {
        &self.cc
    }

    /// Exact zero-order-hold discretisation with sampling time `ts_s` (seconds):
    /// `exp([[Ac, Bc, cc], [0, 0, 0]]·Ts) = [[A, B, d], [0, I, 0]]`.
    ///
    /// # Errors
    /// [`ModelError::InvalidSamplingTime`], [`ModelError::NonFinite`] (drag coefficient times
    /// `E` overflowed) or [`ModelError::DiscretizationFailed`].
    pub fn discretize(&self, ts_s: f64) -> Result<LinearModel, ModelError> {
        check_ts(ts_s)?;
        let (nx, nu) = (self.nx, self.nu);
        let ac = self.state_matrix();
        check_vec("Ac + c·E", &ac, nx * nx)?;
        let ac = to_mat(&ac, nx, nx);
        let n = nx + nu + 1;
        let aug = Mat::from_fn(n, n, |i, j| {
            if i >= nx {
                0.0
            } else if j < nx {
                ac[(i, j)] * ts_s
            } else if j < nx + nu {
                self.bc[i * nu + (j - nx)] * ts_s
            } else {
                self.cc[i] * ts_s
            }
        });
        let e = expm_mat(&aug)?;
        let mut a = Vec::with_capacity(nx * nx);
        let mut b = Vec::with_capacity(nx * nu);
        let mut d = Vec::with_capacity(nx);
        for i in 0..nx {
            a.extend((0..nx).map(|j| e[(i, j)]));
            b.extend((nx..nx + nu).map(|j| e[(i, j)]));
            d.push(e[(i, nx + nu)]);
        }
        LinearModel::new(nx, nu, &a, &b, ts_s)?.with_affine(&d)
    }
}
