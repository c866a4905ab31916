//! The kinematic UAV model of Eq. 1 and its RK4 integration over one control period.
//!
//! UAVs are stored as a structure of arrays so that one pass integrates many of them
//! in SIMD lanes. Within a control period everything but the state is constant
//! (zero-order hold of the disturbances and the setpoint), so the period is flown as
//! `substeps` classical RK4 steps of the ODE
//!
//! ```text
//! x'       = s cos(psi) + eta_x                              (Eq. 1)
//! y'       = s sin(psi) + eta_y
//! psi'     = -(g / s) tan(phi) + eta_psi
//! phi'     = phi_dot + eta_phi                                f(phi, r): second-order roll
//! phi_dot' = omega_n^2 (r - phi) - 2 zeta omega_n phi_dot
//! ```

use crate::trig::{sin_cos, tan};

/// The state xi of one UAV (phi_dot is internal to the roll loop, not part of the MDP).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UavState {
    pub x: f64,
    pub y: f64,
    pub psi: f64,
    pub phi: f64,
    pub phi_dot: f64,
}

/// What is held constant over one control period of one UAV: the drawn disturbances
/// and the roll setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// Airspeed s (m/s).
    pub airspeed: f64,
    pub eta_x: f64,
    pub eta_y: f64,
    pub eta_psi: f64,
    /// Roll-rate disturbance (rad/s): Table 1's eta_phi, 0 under SPEC.md.
    pub eta_phi: f64,
    pub omega_n: f64,
    pub zeta: f64,
    /// Roll setpoint r (rad).
    pub setpoint: f64,
}

impl Default for Held {
    /// Calm air at 10 m/s with the nominal roll loop: the value of padding lanes.
    fn default() -> Self {
        Held {
            airspeed: 10.0,
            eta_x: 0.0,
            eta_y: 0.0,
            eta_psi: 0.0,
            eta_phi: 0.0,
            omega_n: 6.3,
            zeta: 0.5561,
            setpoint: 0.0,
        }
    }
}

/// SIMD width the kernel is written for (f64 lanes).
pub const LANES: usize = 4;

/// Many UAVs as a structure of arrays, padded to a multiple of [`LANES`].
#[derive(Debug, Clone, Default)]
pub struct Fleet {
    len: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    psi: Vec<f64>,
    phi: Vec<f64>,
    phi_dot: Vec<f64>,
    // Per-period coefficients, derived from `Held` when it is set.
    airspeed: Vec<f64>,
    eta_x: Vec<f64>,
    eta_y: Vec<f64>,
    eta_psi: Vec<f64>,
    eta_phi: Vec<f64>,
    g_over_s: Vec<f64>,
    omega_sq: Vec<f64>,
    two_zeta_omega: Vec<f64>,
    setpoint: Vec<f64>,
}

impl Fleet {
    /// A fleet of `len` UAVs at rest at the origin in calm air.
    pub fn new(len: usize, gravity: f64) -> Self {
        let padded = len.div_ceil(LANES) * LANES;
        let zeros = vec![0.0; padded];
        let mut f = Fleet {
            len,
            x: zeros.clone(),
            y: zeros.clone(),
            psi: zeros.clone(),
            phi: zeros.clone(),
            phi_dot: zeros.clone(),
            airspeed: zeros.clone(),
            eta_x: zeros.clone(),
            eta_y: zeros.clone(),
            eta_psi: zeros.clone(),
            eta_phi: zeros.clone(),
            g_over_s: zeros.clone(),
            omega_sq: zeros.clone(),
            two_zeta_omega: zeros.clone(),
            setpoint: zeros,
        };
        for i in 0..padded {
            f.set_held_raw(i, &Held::default(), gravity);
        }
        f
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn state(&self, i: usize) -> UavState {
        assert!(i < self.len, "UAV index {i} out of range 0..{}", self.len);
        UavState { x: self.x[i], y: self.y[i], psi: self.psi[i], phi: self.phi[i], phi_dot: self.phi_dot[i] }
    }

    /// Every UAV's position, x and y (no padding lanes).
    pub fn positions(&self) -> (&[f64], &[f64]) {
        (&self.x[..self.len], &self.y[..self.len])
    }

    /// Every UAV's heading psi and roll phi (no padding lanes).
    pub fn attitudes(&self) -> (&[f64], &[f64]) {
        (&self.psi[..self.len], &self.phi[..self.len])
    }

    pub fn set_state(&mut self, i: usize, s: UavState) {
        assert!(i < self.len, "UAV index {i} out of range 0..{}", self.len);
        self.x[i] = s.x;
        self.y[i] = s.y;
        self.psi[i] = s.psi;
        self.phi[i] = s.phi;
        self.phi_dot[i] = s.phi_dot;
    }

    /// Sets what UAV `i` holds over the next control period.
    pub fn set_held(&mut self, i: usize, h: &Held, gravity: f64) {
        assert!(i < self.len, "UAV index {i} out of range 0..{}", self.len);
        self.set_held_raw(i, h, gravity);
    }

    fn set_held_raw(&mut self, i: usize, h: &Held, gravity: f64) {
        self.airspeed[i] = h.airspeed;
        self.eta_x[i] = h.eta_x;
        self.eta_y[i] = h.eta_y;
        self.eta_psi[i] = h.eta_psi;
        self.eta_phi[i] = h.eta_phi;
        self.g_over_s[i] = gravity / h.airspeed;
        self.omega_sq[i] = h.omega_n * h.omega_n;
        self.two_zeta_omega[i] = 2.0 * h.zeta * h.omega_n;
        self.setpoint[i] = h.setpoint;
    }

    /// Flies every UAV through `substeps` RK4 steps of length `dt` (one control period).
    /// Headings are not wrapped here; the caller wraps at the end of the period.
    pub fn fly(&mut self, dt: f64, substeps: u32) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.fly_avx2(dt, substeps) };
                return;
            }
        }
        self.fly_portable(dt, substeps);
    }

    /// [`Fleet::fly`] one RK4 step at a time, `after` called with every UAV's position after
    /// each (the separation check of one plane); one AVX2 call for the whole period.
    pub fn fly_each(&mut self, dt: f64, substeps: u32, after: &mut dyn FnMut(&[f64], &[f64])) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.fly_each_avx2(dt, substeps, after) };
                return;
            }
        }
        for _ in 0..substeps {
            self.fly_portable(dt, 1);
            after(&self.x[..self.len], &self.y[..self.len]);
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn fly_each_avx2(&mut self, dt: f64, substeps: u32, after: &mut dyn FnMut(&[f64], &[f64])) {
        for _ in 0..substeps {
            self.fly_portable(dt, 1);
            after(&self.x[..self.len], &self.y[..self.len]);
        }
    }

    /// The same kernel compiled for AVX2. No FMA is enabled, and Rust never fuses a
    /// multiply and an add by itself, so every lane computes the same bits as the
    /// portable build: the choice of code path does not change results.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn fly_avx2(&mut self, dt: f64, substeps: u32) {
        self.fly_portable(dt, substeps);
    }

    #[inline(always)]
    fn fly_portable(&mut self, dt: f64, substeps: u32) {
        let n = self.x.len();
        let mut i = 0;
        while i < n {
            let r = i..i + LANES;
            let mut lane = Lanes {
                x: self.x[r.clone()].try_into().unwrap(),
                y: self.y[r.clone()].try_into().unwrap(),
                psi: self.psi[r.clone()].try_into().unwrap(),
                phi: self.phi[r.clone()].try_into().unwrap(),
                p: self.phi_dot[r.clone()].try_into().unwrap(),
            };
            let k = Coeffs {
                s: self.airspeed[r.clone()].try_into().unwrap(),
                ex: self.eta_x[r.clone()].try_into().unwrap(),
                ey: self.eta_y[r.clone()].try_into().unwrap(),
                ep: self.eta_psi[r.clone()].try_into().unwrap(),
                er: self.eta_phi[r.clone()].try_into().unwrap(),
                gs: self.g_over_s[r.clone()].try_into().unwrap(),
                w2: self.omega_sq[r.clone()].try_into().unwrap(),
                zw2: self.two_zeta_omega[r.clone()].try_into().unwrap(),
                sp: self.setpoint[r.clone()].try_into().unwrap(),
            };
            for _ in 0..substeps {
                rk4_step(&mut lane, &k, dt);
            }
            self.x[r.clone()].copy_from_slice(&lane.x);
            self.y[r.clone()].copy_from_slice(&lane.y);
            self.psi[r.clone()].copy_from_slice(&lane.psi);
            self.phi[r.clone()].copy_from_slice(&lane.phi);
            self.phi_dot[r].copy_from_slice(&lane.p);
            i += LANES;
        }
    }

    /// [`Fleet::fly`] for several fleets at once, their UAVs packed into the same SIMD
    /// lanes: a fleet of two UAVs (a leader-follower pair) fills half of a group of
    /// [`LANES`] alone. Each lane computes what it would alone, so every fleet ends with
    /// the bits `fly` gives it.
    pub fn fly_together(fleets: &mut [&mut Fleet], dt: f64, substeps: u32) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { Self::fly_together_avx2(fleets, dt, substeps) };
                return;
            }
        }
        Self::fly_together_portable(fleets, dt, substeps);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn fly_together_avx2(fleets: &mut [&mut Fleet], dt: f64, substeps: u32) {
        Self::fly_together_portable(fleets, dt, substeps);
    }

    #[inline(always)]
    fn fly_together_portable(fleets: &mut [&mut Fleet], dt: f64, substeps: u32) {
        let lens: Vec<usize> = fleets.iter().map(|f| f.len).collect();
        let uavs: Vec<(usize, usize)> =
            lens.iter().enumerate().flat_map(|(f, &n)| (0..n).map(move |i| (f, i))).collect();
        for group in uavs.chunks(LANES) {
            // Lanes past the last UAV repeat the first: valid numbers, never stored.
            let (mut lane, k) = {
                let at = |l: usize| group.get(l).copied().unwrap_or(group[0]);
                let get = |v: fn(&Fleet) -> &Vec<f64>| -> L {
                    std::array::from_fn(|l| {
                        let (f, i) = at(l);
                        v(fleets[f])[i]
                    })
                };
                let lane = Lanes {
                    x: get(|f| &f.x),
                    y: get(|f| &f.y),
                    psi: get(|f| &f.psi),
                    phi: get(|f| &f.phi),
                    p: get(|f| &f.phi_dot),
                };
                let k = Coeffs {
                    s: get(|f| &f.airspeed),
                    ex: get(|f| &f.eta_x),
                    ey: get(|f| &f.eta_y),
                    ep: get(|f| &f.eta_psi),
                    er: get(|f| &f.eta_phi),
                    gs: get(|f| &f.g_over_s),
                    w2: get(|f| &f.omega_sq),
                    zw2: get(|f| &f.two_zeta_omega),
                    sp: get(|f| &f.setpoint),
                };
                (lane, k)
            };
            for _ in 0..substeps {
                rk4_step(&mut lane, &k, dt);
            }
            for (l, &(f, i)) in group.iter().enumerate() {
                let fl = &mut *fleets[f];
                (fl.x[i], fl.y[i], fl.psi[i], fl.phi[i], fl.phi_dot[i]) =
                    (lane.x[l], lane.y[l], lane.psi[l], lane.phi[l], lane.p[l]);
            }
        }
    }

    /// Wraps every heading to [-pi, pi).
    pub fn wrap_headings(&mut self) {
        for psi in &mut self.psi[..self.len] {
            *psi = crate::angles::wrap(*psi);
        }
    }
}

type L = [f64; LANES];

struct Lanes {
    x: L,
    y: L,
    psi: L,
    phi: L,
    p: L,
}

struct Coeffs {
    s: L,
    ex: L,
    ey: L,
    ep: L,
    er: L,
    gs: L,
    w2: L,
    zw2: L,
    sp: L,
}

/// Derivatives of Eq. 1 at (psi, phi, phi_dot) for every lane; x and y do not feed back.
#[inline(always)]
fn deriv(psi: &L, phi: &L, p: &L, k: &Coeffs) -> (L, L, L, L, L) {
    let (mut dx, mut dy, mut dpsi, mut dphi, mut dp) =
        ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        let (s, c) = sin_cos(psi[l]);
        dx[l] = k.s[l] * c + k.ex[l];
        dy[l] = k.s[l] * s + k.ey[l];
        dpsi[l] = -k.gs[l] * tan(phi[l]) + k.ep[l];
        dphi[l] = p[l] + k.er[l];
        dp[l] = k.w2[l] * (k.sp[l] - phi[l]) - k.zw2[l] * p[l];
    }
    (dx, dy, dpsi, dphi, dp)
}

#[inline(always)]
fn offset(a: &L, d: &L, h: f64) -> L {
    let mut o = [0.0; LANES];
    for l in 0..LANES {
        o[l] = a[l] + h * d[l];
    }
    o
}

/// One classical RK4 step of length `dt` for every lane.
#[inline(always)]
fn rk4_step(u: &mut Lanes, k: &Coeffs, dt: f64) {
    let h2 = 0.5 * dt;
    let (x1, y1, a1, b1, c1) = deriv(&u.psi, &u.phi, &u.p, k);
    let (x2, y2, a2, b2, c2) = deriv(&offset(&u.psi, &a1, h2), &offset(&u.phi, &b1, h2), &offset(&u.p, &c1, h2), k);
    let (x3, y3, a3, b3, c3) = deriv(&offset(&u.psi, &a2, h2), &offset(&u.phi, &b2, h2), &offset(&u.p, &c2, h2), k);
    let (x4, y4, a4, b4, c4) = deriv(&offset(&u.psi, &a3, dt), &offset(&u.phi, &b3, dt), &offset(&u.p, &c3, dt), k);
    let w = dt / 6.0;
    for l in 0..LANES {
        u.x[l] += w * (x1[l] + 2.0 * (x2[l] + x3[l]) + x4[l]);
        u.y[l] += w * (y1[l] + 2.0 * (y2[l] + y3[l]) + y4[l]);
        u.psi[l] += w * (a1[l] + 2.0 * (a2[l] + a3[l]) + a4[l]);
        u.phi[l] += w * (b1[l] + 2.0 * (b2[l] + b3[l]) + b4[l]);
        u.p[l] += w * (c1[l] + 2.0 * (c2[l] + c3[l]) + c4[l]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.8;

    fn calm(setpoint: f64) -> Held {
        Held { setpoint, ..Held::default() }
    }

    #[test]
    fn fleets_flown_together_end_with_the_bits_each_gets_alone() {
        // Fleets of 2, 3 and 1 UAVs (6 UAVs: one full group of lanes and a part one).
        let make = |len: usize, k: f64| {
            let mut f = Fleet::new(len, G);
            for i in 0..len {
                let v = k + i as f64;
                f.set_state(i, UavState { x: v, y: -v, psi: 0.3 * v, phi: 0.01 * v, phi_dot: -0.02 * v });
                let h = Held {
                    airspeed: 9.0 + 0.1 * v,
                    eta_x: 0.2,
                    eta_y: -0.1 * v,
                    eta_psi: 0.01 * v,
                    eta_phi: 0.001,
                    omega_n: 6.3,
                    zeta: 0.55,
                    setpoint: 0.2 - 0.05 * v,
                };
                f.set_held(i, &h, G);
            }
            f
        };
        let (mut a, mut b, mut c) = (make(2, 1.0), make(3, 5.0), make(1, -2.0));
        let (mut a1, mut b1, mut c1) = (a.clone(), b.clone(), c.clone());
        Fleet::fly_together(&mut [&mut a, &mut b, &mut c], 0.05, 20);
        for f in [&mut a1, &mut b1, &mut c1] {
            f.fly(0.05, 20);
        }
        for (together, alone) in [(&a, &a1), (&b, &b1), (&c, &c1)] {
            for i in 0..together.len() {
                assert_eq!(together.state(i), alone.state(i), "UAV {i}");
            }
        }
    }

    #[test]
    fn straight_flight_moves_s_times_t_per_period() {
        let mut f = Fleet::new(3, G);
        let headings = [0.0, 1.0, -2.5];
        for (i, &psi) in headings.iter().enumerate() {
            f.set_state(i, UavState { psi, ..Default::default() });
            f.set_held(i, &Held { airspeed: 12.5, ..calm(0.0) }, G);
        }
        for period in 1..=5 {
            f.fly(0.05, 20);
            for (i, &psi) in headings.iter().enumerate() {
                let s = f.state(i);
                let d = 12.5 * period as f64;
                assert!((s.x - d * psi.cos()).abs() < 1e-11, "uav {i} x {}", s.x);
                assert!((s.y - d * psi.sin()).abs() < 1e-11, "uav {i} y {}", s.y);
                assert_eq!(s.psi, psi);
            }
        }
    }

    #[test]
    fn wind_adds_its_drift() {
        let mut f = Fleet::new(1, G);
        f.set_held(0, &Held { eta_x: 0.7, eta_y: -0.3, ..calm(0.0) }, G);
        f.fly(0.05, 20);
        let s = f.state(0);
        assert!((s.x - 10.7).abs() < 1e-12 && (s.y + 0.3).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn steady_bank_turns_at_minus_g_over_s_tan_phi() {
        // Held at the setpoint with phi_dot = 0, the roll stays put and the heading
        // rate is exactly -(g/s) tan(phi): positive roll turns clockwise (Eq. 1).
        for &phi in &[0.2f64, -0.35, 0.5] {
            let mut f = Fleet::new(1, G);
            f.set_state(0, UavState { phi, ..Default::default() });
            f.set_held(0, &calm(phi), G);
            f.fly(0.05, 20);
            let s = f.state(0);
            let rate = -(G / 10.0) * phi.tan();
            assert!((s.psi - rate).abs() < 1e-12, "phi {phi}: psi {} want {rate}", s.psi);
            assert!((s.phi - phi).abs() < 1e-15);
            // And the path is the arc of radius s / |rate|.
            let radius = 10.0 / rate.abs();
            let chord = (s.x * s.x + s.y * s.y).sqrt();
            let want = 2.0 * radius * (rate.abs() / 2.0).sin();
            assert!((chord - want).abs() < 1e-8, "chord {chord} want {want}");
        }
    }

    #[test]
    fn roll_step_overshoot_matches_second_order_response() {
        let (wn, zeta, step) = (6.3f64, 0.5561f64, 0.25f64);
        let mut f = Fleet::new(1, G);
        f.set_held(0, &calm(step), G);
        // Sample the response finely: one RK4 step per call, 2000 steps of 1 ms.
        let mut peak = 0.0f64;
        let mut t_peak = 0.0;
        for i in 1..=2000 {
            f.fly(0.001, 1);
            let phi = f.state(0).phi;
            if phi > peak {
                peak = phi;
                t_peak = i as f64 * 0.001;
            }
        }
        let want = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        let got = peak / step - 1.0;
        assert!((got - want).abs() < 0.01 * want, "overshoot {got} want {want}");
        let t_want = std::f64::consts::PI / (wn * (1.0 - zeta * zeta).sqrt());
        assert!((t_peak - t_want).abs() < 2e-3, "peak time {t_peak} want {t_want}");
        // The production step (dt = 0.05) tracks the analytic response too.
        let mut g = Fleet::new(1, G);
        g.set_held(0, &calm(step), G);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        for i in 1..=20 {
            g.fly(0.05, 1);
            let t = 0.05 * i as f64;
            let analytic = step
                * (1.0
                    - (-zeta * wn * t).exp() * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin()));
            assert!((g.state(0).phi - analytic).abs() < 2e-4 * step, "t {t}");
        }
    }

    #[test]
    fn a_roll_rate_disturbance_offsets_the_steady_roll() {
        // phi' = phi_dot + eta_phi, phi_dot' = w^2 (r - phi) - 2 zeta w phi_dot: at rest
        // phi_dot = -eta_phi and phi = r + 2 zeta eta_phi / w.
        let mut f = Fleet::new(1, G);
        f.set_held(0, &Held { eta_phi: 0.1, ..calm(0.2) }, G);
        f.fly(0.05, 400);
        let want = 0.2 + 2.0 * 0.5561 * 0.1 / 6.3;
        assert!((f.state(0).phi - want).abs() < 1e-9, "phi {} want {want}", f.state(0).phi);
    }

    #[test]
    fn lanes_are_independent_of_their_neighbours() {
        // The same UAV gives the same bits whether it flies alone or among others.
        let u = UavState { x: 3.0, y: -4.0, psi: 0.4, phi: 0.1, phi_dot: -0.2 };
        let h = Held {
            airspeed: 9.3,
            eta_x: 0.5,
            eta_y: -1.1,
            eta_psi: 0.01,
            eta_phi: 0.02,
            omega_n: 6.25,
            zeta: 0.56,
            setpoint: 0.3,
        };
        let mut alone = Fleet::new(1, G);
        alone.set_state(0, u);
        alone.set_held(0, &h, G);
        alone.fly(0.05, 20);
        let mut many = Fleet::new(7, G);
        for i in 0..7 {
            many.set_state(i, UavState { psi: i as f64, ..u });
            many.set_held(i, &Held { setpoint: -0.2 * i as f64, ..h }, G);
        }
        many.set_state(5, u);
        many.set_held(5, &h, G);
        many.fly(0.05, 20);
        assert_eq!(alone.state(0), many.state(5));
        // And the portable path computes what the dispatched path computes.
        let mut portable = Fleet::new(1, G);
        portable.set_state(0, u);
        portable.set_held(0, &h, G);
        portable.fly_portable(0.05, 20);
        assert_eq!(alone.state(0), portable.state(0));
    }
}
