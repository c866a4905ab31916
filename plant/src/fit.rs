//! Fits the kinematic model's roll loop to a measured roll response: the simulator's
//! second-order autopilot (SPEC: phi'' = omega_n^2 (r - phi) - 2 zeta omega_n phi') with
//! the omega_n and zeta that make it fly the measured setpoint history closest to the
//! measured roll, in the least-squares sense.

/// A measured roll response: samples at times `t` (s, increasing), the roll setpoint in force
/// (rad) and the measured roll (rad).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RollTrace {
    pub t: Vec<f64>,
    pub setpoint: Vec<f64>,
    pub roll: Vec<f64>,
}

/// The fitted roll loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RollFit {
    /// Natural frequency (rad/s).
    pub omega_n: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Root-mean-square roll error of the fitted model against the measurement (rad).
    pub rms_rad: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FitError {
    #[error("a roll trace needs at least 20 samples, this one has {0}")]
    TooShort(usize),
    #[error("the trace's columns differ in length (t {t}, setpoint {setpoint}, roll {roll})")]
    Ragged { t: usize, setpoint: usize, roll: usize },
    #[error("sample {0} is not finite or its time does not increase")]
    BadSample(usize),
    #[error("the setpoint never changes: a roll response needs a step")]
    NoStep,
}

/// The search box (rad/s and ratio): wide enough for any airframe's roll autopilot.
const OMEGA: (f64, f64) = (0.3, 20.0);
const ZETA: (f64, f64) = (0.05, 2.0);

impl RollTrace {
    fn check(&self) -> Result<(), FitError> {
        let n = self.t.len();
        if self.setpoint.len() != n || self.roll.len() != n {
            return Err(FitError::Ragged { t: n, setpoint: self.setpoint.len(), roll: self.roll.len() });
        }
        if n < 20 {
            return Err(FitError::TooShort(n));
        }
        for i in 0..n {
            let ok = self.t[i].is_finite()
                && self.setpoint[i].is_finite()
                && self.roll[i].is_finite()
                && (i == 0 || self.t[i] > self.t[i - 1]);
            if !ok {
                return Err(FitError::BadSample(i));
            }
        }
        let (lo, hi) = self.setpoint.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| (a.min(r), b.max(r)));
        if hi - lo < 1e-3 {
            return Err(FitError::NoStep);
        }
        Ok(())
    }
}

/// The model's roll at each sample time, starting from the measured roll at rest, each
/// setpoint held until the next sample (RK4, steps of at most 5 ms).
pub fn simulate(omega_n: f64, zeta: f64, trace: &RollTrace) -> Vec<f64> {
    let accel = |phi: f64, rate: f64, r: f64| omega_n * omega_n * (r - phi) - 2.0 * zeta * omega_n * rate;
    let (mut phi, mut rate) = (trace.roll.first().copied().unwrap_or(0.0), 0.0);
    let mut out = Vec::with_capacity(trace.t.len());
    for i in 0..trace.t.len() {
        if i > 0 {
            let (span, r) = (trace.t[i] - trace.t[i - 1], trace.setpoint[i - 1]);
            let n = (span / 0.005).ceil().max(1.0) as usize;
            let h = span / n as f64;
            for _ in 0..n {
                let (k1p, k1v) = (rate, accel(phi, rate, r));
                let (k2p, k2v) = (rate + 0.5 * h * k1v, accel(phi + 0.5 * h * k1p, rate + 0.5 * h * k1v, r));
                let (k3p, k3v) = (rate + 0.5 * h * k2v, accel(phi + 0.5 * h * k2p, rate + 0.5 * h * k2v, r));
                let (k4p, k4v) = (rate + h * k3v, accel(phi + h * k3p, rate + h * k3v, r));
                phi += h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
                rate += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
        }
        out.push(phi);
    }
    out
}

fn rms(omega_n: f64, zeta: f64, trace: &RollTrace) -> f64 {
    let model = simulate(omega_n, zeta, trace);
    let sse: f64 = model.iter().zip(&trace.roll).map(|(m, r)| (m - r).powi(2)).sum();
    (sse / trace.roll.len() as f64).sqrt()
}

/// The (omega_n, zeta) of least roll error: a grid over the search box, then shrinking
/// grids around the best point (the error surface of a second-order step response is smooth
/// and has one basin inside the box).
pub fn fit_roll(trace: &RollTrace) -> Result<RollFit, FitError> {
    trace.check()?;
    let (mut w, mut z) = (OMEGA, ZETA);
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for _round in 0..14 {
        let k = 20;
        for i in 0..=k {
            for j in 0..=k {
                let wn = w.0 + (w.1 - w.0) * i as f64 / k as f64;
                let ze = z.0 + (z.1 - z.0) * j as f64 / k as f64;
                let e = rms(wn, ze, trace);
                if e < best.0 {
                    best = (e, wn, ze);
                }
            }
        }
        // The next grid: three cells of this one on each side of the best point (the error
        // valley runs diagonally in the overdamped range: a narrower window can lose it).
        let (dw, dz) = (3.0 * (w.1 - w.0) / k as f64, 3.0 * (z.1 - z.0) / k as f64);
        w = ((best.1 - dw).max(OMEGA.0), (best.1 + dw).min(OMEGA.1));
        z = ((best.2 - dz).max(ZETA.0), (best.2 + dz).min(ZETA.1));
    }
    Ok(RollFit { omega_n: best.1, zeta: best.2, rms_rad: best.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps of +15, 0 and -30 deg, 50 Hz, flown by the model itself.
    fn steps(omega_n: f64, zeta: f64) -> RollTrace {
        let mut tr = RollTrace::default();
        for i in 0..1500 {
            let t = i as f64 * 0.02;
            let r = match t {
                t if t < 1.0 => 0.0,
                t if t < 11.0 => 15f64.to_radians(),
                t if t < 20.0 => 0.0,
                _ => -30f64.to_radians(),
            };
            tr.t.push(t);
            tr.setpoint.push(r);
        }
        tr.roll = vec![0.0; tr.t.len()];
        tr.roll = simulate(omega_n, zeta, &tr);
        tr
    }

    #[test]
    fn a_model_response_gives_back_its_own_parameters() {
        for (wn, ze) in [(4.9, 0.62), (6.3, 0.5561), (1.5, 1.1)] {
            let f = fit_roll(&steps(wn, ze)).unwrap();
            assert!((f.omega_n - wn).abs() < 0.01 * wn, "{f:?} for {wn}");
            assert!((f.zeta - ze).abs() < 0.01 * ze, "{f:?} for {ze}");
            assert!(f.rms_rad < 1e-4, "{f:?}");
        }
    }

    #[test]
    fn a_noisy_response_gives_parameters_close_to_the_truth() {
        let mut tr = steps(5.0, 0.6);
        // Deterministic +-0.5 deg noise.
        for (i, r) in tr.roll.iter_mut().enumerate() {
            *r += 0.5f64.to_radians() * ((i as f64 * 12.9898).sin() * 43_758.545).fract().mul_add(2.0, -1.0);
        }
        let f = fit_roll(&tr).unwrap();
        assert!((f.omega_n - 5.0).abs() < 0.25 && (f.zeta - 0.6).abs() < 0.05, "{f:?}");
    }

    #[test]
    fn bad_traces_are_refused_with_a_reason() {
        assert_eq!(fit_roll(&RollTrace::default()), Err(FitError::TooShort(0)));
        let mut tr = steps(5.0, 0.6);
        tr.roll.pop();
        assert!(matches!(fit_roll(&tr), Err(FitError::Ragged { .. })));
        let mut tr = steps(5.0, 0.6);
        tr.roll[7] = f64::NAN;
        assert_eq!(fit_roll(&tr), Err(FitError::BadSample(7)));
        let mut tr = steps(5.0, 0.6);
        tr.setpoint.iter_mut().for_each(|r| *r = 0.1);
        assert_eq!(fit_roll(&tr), Err(FitError::NoStep));
    }
}
