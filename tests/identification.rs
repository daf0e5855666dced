//! Identification of the restitution coefficient and of the force⇄impulse map
//! T(m, v) = T₀ (m/m_ref)^a (v/v_ref)^b from impacts with known truth: a noisy table with
//! outliers; impacts of a point mass on a Hertzian (Hunt–Crossley) contact and on a
//! mass-normalised spring-damper, integrated here as oracles sharing no code with the library;
//! raw logs of simulated bounces under gravity, cut into impacts by `extract_impacts`; and the
//! files' parsing, with and without the effective-mass column.

use preimpact::impact::{
    extract_impacts, identify, read_impact_file, ExtractionSettings, ImpactFile, ImpactMaterial,
    ImpactSample,
};

/// A small deterministic generator (xorshift) so the test needs no RNG dependency of its own.
struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

#[test]
fn table_with_noise_and_outliers_recovers_truth() {
    let (e_true, t_true) = (0.22, 0.008);
    let mut rng = Rng(42);
    let mut samples = Vec::new();
    for i in 0..60 {
        let v = -(0.02 + 0.1 * rng.uniform());
        let force = 10.0 + 30.0 * rng.uniform();
        let mut s = ImpactSample {
            v_before: v * (1.0 + 0.02 * rng.normal()),
            v_after: -e_true * v * (1.0 + 0.05 * rng.normal()),
            peak_force: force * (1.0 + 0.03 * rng.normal()),
            impulse: force * t_true * (1.0 + 0.03 * rng.normal()),
            effective_mass: None,
        };
        if i % 10 == 0 {
            // A bad impact (a double hit, a clipped sensor): wildly off.
            s.v_after *= 4.0;
            s.peak_force *= 0.2;
        }
        samples.push(s);
    }
    samples.push(ImpactSample {
        v_before: 0.05,
        v_after: 0.01,
        peak_force: 5.0,
        impulse: 0.04,
        effective_mass: None,
    });
    let id = identify(&samples).unwrap();
    // The six bad impacts are off the map by a factor 5 in T: the outlier pass rejects exactly
    // them, and the approaching-check the one that does not approach.
    assert_eq!(id.impacts, 54, "{:?}", id.rejected);
    assert_eq!(id.rejected.len(), 7, "{:?}", id.rejected);
    for i in (0..60).step_by(10) {
        let tag = format!("impact {}: duration", i + 1);
        assert!(
            id.rejected.iter().any(|r| r.starts_with(&tag)),
            "{tag}: {:?}",
            id.rejected
        );
    }
    assert!(id
        .rejected
        .iter()
        .any(|r| r.starts_with("impact 61: v_before")));
    assert_eq!(id.samples.len(), id.impacts);
    // T does not depend on the speed here: b ≈ 0 within its standard error, a unknown.
    assert!(id.speed_exponent_identified && !id.mass_exponent_identified);
    let se = id.speed_exponent_std_error.unwrap();
    assert!(
        id.speed_exponent.abs() < 3.0 * se && se < 0.05,
        "b = {} ± {se}",
        id.speed_exponent
    );
    // ln T scatters by √2 · 3 % (peak and impulse noise): the RMS is relative, the spread is
    // that scatter in seconds at T₀.
    let sigma = 0.03 * 2f64.sqrt();
    assert!(
        (id.duration_fit_rms - sigma).abs() < 0.01,
        "rms {}",
        id.duration_fit_rms
    );
    assert!(
        (id.effective_duration_spread / (sigma * t_true) - 1.0).abs() < 0.3,
        "spread {}",
        id.effective_duration_spread
    );
    assert!(
        (id.restitution - e_true).abs() < 0.02,
        "e = {}",
        id.restitution
    );
    assert!(
        (id.effective_duration - t_true).abs() < 0.03 * t_true,
        "T = {}",
        id.effective_duration
    );
    assert!(id.restitution_spread > 0.0 && id.restitution_spread < 0.05);
}

#[test]
fn no_usable_impact_is_an_error() {
    let s = ImpactSample {
        v_before: 0.1,
        v_after: 0.0,
        peak_force: 1.0,
        impulse: 0.01,
        effective_mass: None,
    };
    assert!(identify(&[s]).is_err());
    assert!(identify(&[]).is_err());
}

/// A log `(t, v_n, f_n, m_eff)`, the truth `(e, T_eff)` of each impact in it, and the index of
/// each impact's first logged force above the default threshold (2 N).
struct Bounces {
    t: Vec<f64>,
    v_n: Vec<f64>,
    f_n: Vec<f64>,
    m_eff: Vec<f64>,
    truth: Vec<(f64, f64)>,
    first_contact: Vec<usize>,
}

/// A tool of mass `m` driven onto a Hunt–Crossley surface (`f = k δ^1.5 (1 + 1.5 α δ̇)`, the usual
/// model of an impact: force continuous at touch-down, restitution `≈ 1 − α v`), integrated
/// finely, once per `(m, v0)` of `approaches`. Throughout, the controller (gravity compensated)
/// accelerates it gently by `a`, which a plain average of the velocity would mistake for a speed
/// change. Returns a jittery ~1 kHz log with sensor noise and, per impact, the exact
/// `(e, impulse / peak force)`, with e defined as eq. 10 needs it: `v⁺ = v⁻ + P/m` for the
/// contact impulse P, at the impact instant (the force centroid), where `v⁻` is the velocity the
/// free motion would have there. The logged effective mass wobbles by ±5 % about m within each
/// approach (the arm moving through configurations), so each sample's value is distinct.
fn simulate_bounces(rng: &mut Rng, approaches: &[(f64, f64)]) -> Bounces {
    let (k, alpha, a) = (1.0e7, 15.0, 0.5);
    let dt = 1e-6;
    let mut b = Bounces {
        t: Vec::new(),
        v_n: Vec::new(),
        f_n: Vec::new(),
        m_eff: Vec::new(),
        truth: Vec::new(),
        first_contact: Vec::new(),
    };
    let mut t = 0.0;
    for &(m, v0) in approaches {
        // Start 40 ms before contact with the speed that reaches the surface at −v0.
        let (mut x, mut v) = (
            (v0 + a * 0.04) * 0.04 - 0.5 * a * 0.04 * 0.04,
            -v0 - a * 0.04,
        );
        let (mut in_contact, mut done, mut logged_contact) = (false, false, false);
        let (mut v_in, mut t_in, mut impulse, mut moment, mut peak) = (0.0, 0.0, 0.0, 0.0, 0.0f64);
        let mut next_log = t;
        let end = t + 0.12;
        while t < end {
            let depth = (-x).max(0.0);
            let f = (k * depth.powf(1.5) * (1.0 - 1.5 * alpha * v)).max(0.0);
            if f > 0.0 && !in_contact && !done {
                in_contact = true;
                v_in = v;
                t_in = t;
            }
            if in_contact && f == 0.0 {
                in_contact = false;
                done = true;
                let v_minus = v_in + a * (moment / impulse - t_in);
                b.truth
                    .push((-(v_minus + impulse / m) / v_minus, impulse / peak));
            }
            if in_contact {
                impulse += f * dt;
                moment += f * dt * t;
                peak = peak.max(f);
            }
            if t >= next_log {
                let f_logged = f + 0.2 * rng.normal();
                if f_logged > 2.0 && !logged_contact {
                    logged_contact = true;
                    b.first_contact.push(b.t.len());
                }
                b.t.push(t);
                b.v_n.push(v + 1e-4 * rng.normal());
                b.f_n.push(f_logged);
                b.m_eff
                    .push(m * (1.0 + 0.05 * (2.0 * std::f64::consts::PI * t / 0.013).sin()));
                next_log += 1e-3 * (1.0 + 0.1 * rng.uniform());
            }
            v += (f / m + a) * dt;
            x += v * dt;
            t += dt;
        }
        // The controller takes the tool away before the next approach.
        t += 0.05;
    }
    b
}

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

#[test]
fn raw_logs_of_simulated_bounces_recover_truth() {
    let mut rng = Rng(7);
    let speeds = [0.08, 0.075, 0.085, 0.08, 0.078, 0.082, 0.079];
    let approaches: Vec<(f64, f64)> = speeds.iter().map(|&v| (3.0, v)).collect();
    let Bounces {
        t, v_n, f_n, truth, ..
    } = simulate_bounces(&mut rng, &approaches);
    assert_eq!(truth.len(), speeds.len(), "each approach bounces once");
    let e_true = median(truth.iter().map(|x| x.0).collect());
    let t_true = median(truth.iter().map(|x| x.1).collect());
    let samples = extract_impacts(&t, &v_n, &f_n, None, &ExtractionSettings::default());
    assert_eq!(samples.len(), speeds.len(), "{samples:?}");
    let id = identify(&samples).unwrap();
    assert!(
        (id.restitution - e_true).abs() < 0.01,
        "e {} vs {}",
        id.restitution,
        e_true
    );
    assert!(
        (id.effective_duration - t_true).abs() < 0.03 * t_true,
        "T {} vs {}",
        id.effective_duration,
        t_true
    );
}

#[test]
fn impact_files_are_read_with_line_numbers() {
    let dir = std::env::temp_dir().join(format!("preimpact-identify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let table = dir.join("table.csv");
    std::fs::write(
        &table,
        "v_before,v_after,peak_force,impulse\n-0.1,0.02,20,0.2\n-0.2,0.05,40,0.4\n",
    )
    .unwrap();
    assert!(matches!(read_impact_file(&table).unwrap(), ImpactFile::Table(s) if s.len() == 2));
    let log = dir.join("log.csv");
    std::fs::write(&log, "t,v_n,f_n\n0,0,0\n0.001,0,0\n").unwrap();
    assert!(matches!(read_impact_file(&log).unwrap(), ImpactFile::Log { t, .. } if t.len() == 2));
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, "t,v_n,f_n\n0,0,0\n0.001,x,0\n").unwrap();
    let msg = read_impact_file(&bad).unwrap_err().to_string();
    assert!(msg.contains(":3:") && msg.contains("'x'"), "{msg}");
    std::fs::write(&bad, "t,v_n,f_n\n0.1,0,0\n0.05,0,0\n").unwrap();
    assert!(read_impact_file(&bad)
        .unwrap_err()
        .to_string()
        .contains("does not increase"));
    std::fs::write(&bad, "a,b\n1,2\n").unwrap();
    assert!(read_impact_file(&bad)
        .unwrap_err()
        .to_string()
        .contains(":1:"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// What the oracle's impact gave: `(v⁺, peak force, impulse)`, normal components.
type Impact = (f64, f64, f64);

/// A point mass `m` hitting a fixed surface at speed `v` (no other force), integrated by RK4 at a
/// step of 0.1 µs (2·10⁴–10⁵ steps per contact) for the penetration δ under the contact force
/// `force(m, δ, δ̇) ≥ 0`. The contact ends when the mass moves out and the force has vanished (a
/// real contact lets go at zero force).
fn collide(m: f64, v: f64, force: impl Fn(f64, f64, f64) -> f64) -> Impact {
    let dt = 1e-7;
    let acc = |d: f64, dd: f64| -force(m, d, dd) / m;
    let (mut d, mut dd, mut peak) = (0.0f64, v, 0.0f64);
    loop {
        let k1 = (dd, acc(d, dd));
        let k2 = (
            dd + 0.5 * dt * k1.1,
            acc(d + 0.5 * dt * k1.0, dd + 0.5 * dt * k1.1),
        );
        let k3 = (
            dd + 0.5 * dt * k2.1,
            acc(d + 0.5 * dt * k2.0, dd + 0.5 * dt * k2.1),
        );
        let k4 = (dd + dt * k3.1, acc(d + dt * k3.0, dd + dt * k3.1));
        d += dt / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
        dd += dt / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
        let f = force(m, d, dd);
        peak = peak.max(f);
        if dd < 0.0 && f <= 0.0 {
            // Free motion from here on: the impulse is the momentum change.
            return (-dd, peak, m * (v - dd));
        }
    }
}

/// Hertz's law with Hunt–Crossley damping, `F = k δ^{3/2} (1 + 3/2 α δ̇)`: e ≈ 1 − α v (0.96–0.99
/// here); `T ∝ m^{2/5} v^{−1/5}` exactly without damping (`ImpactMaterial`'s doc), and with it
/// the mass exponent stays 2/5 (the law scales with αv only).
fn hertz(_m: f64, d: f64, dd: f64) -> f64 {
    let (k, alpha) = (5.0e8, 2.0);
    if d <= 0.0 {
        return 0.0;
    }
    (k * d.powf(1.5) * (1.0 + 1.5 * alpha * dd)).max(0.0)
}

/// MuJoCo's acceleration-level soft contact, `δ̈ = −ω² δ − 2ζω δ̇` while the force
/// `m (ω² δ + 2ζω δ̇)` is positive: e and T the same for every mass and speed.
fn mass_normalised(m: f64, d: f64, dd: f64) -> f64 {
    let (omega, zeta) = (600.0, 0.5);
    if d <= 0.0 {
        return 0.0;
    }
    (m * (omega * omega * d + 2.0 * zeta * omega * dd)).max(0.0)
}

/// The calibration grid: Panda-like effective masses and the 5–20 mm/s approach speeds that give
/// 20–30 N on a stiff surface (DESIGN), each impact measured with `noise` relative error on the
/// peak force and the impulse.
const MASSES: [f64; 4] = [4.0, 5.5, 7.0, 8.5];
const SPEEDS: [f64; 4] = [0.005, 0.008, 0.012, 0.02];

fn calibration(
    masses: &[f64],
    speeds: &[f64],
    law: fn(f64, f64, f64) -> f64,
    noise: f64,
    rng: &mut Rng,
) -> Vec<ImpactSample> {
    let mut out = Vec::new();
    for &m in masses {
        for &v in speeds {
            let (v_after, peak, impulse) = collide(m, v, law);
            out.push(ImpactSample {
                v_before: -v,
                v_after,
                peak_force: peak * (1.0 + noise * rng.normal()),
                impulse: impulse * (1.0 + noise * rng.normal()),
                effective_mass: Some(m),
            });
        }
    }
    out
}

fn geometric_mean(x: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = x.fold((0.0, 0.0), |(s, n), v| (s + v.ln(), n + 1.0));
    (s / n).exp()
}

/// The controller's use of the map, checked by the oracle: the impulse `material` asks for a
/// 25 N peak at mass `m`, the approach speed eq. 10 gives for it, and the relative error of the
/// oracle's peak force at that (m, v). Returns (error, v).
fn force_reproduced(
    material: &ImpactMaterial,
    law: fn(f64, f64, f64) -> f64,
    m: f64,
) -> (f64, f64) {
    let desired = 25.0;
    let p = material.impulse_for_force(desired, m);
    let v = p / ((1.0 + material.restitution) * m);
    let (_, peak, _) = collide(m, v, law);
    (peak / desired - 1.0, v)
}

/// The force test's (m, v) must be inside the calibration range and none of its impacts.
fn check_inside(m: f64, v: f64) {
    assert!(!MASSES.contains(&m) && m > MASSES[0] && m < MASSES[3]);
    assert!(
        v > SPEEDS[0] && v < SPEEDS[3],
        "v = {v} is outside the calibration range"
    );
}

/// Measured: a = 0.394 ± 0.005, b = −0.205 ± 0.003, T₀ +0.1 % off the oracle's, the clipped
/// impact rejected.
#[test]
fn hertz_impacts_give_the_hertz_exponents() {
    let mut rng = Rng(11);
    let mut samples = calibration(&MASSES, &SPEEDS, hertz, 0.005, &mut rng);
    // A clipped force sensor: the peak reads 30 % low, T 40 % long.
    samples[6].peak_force *= 0.7;
    let id = identify(&samples).unwrap();
    assert_eq!(id.impacts, 15, "{:?}", id.rejected);
    assert!(
        id.rejected.len() == 1 && id.rejected[0].starts_with("impact 7: duration"),
        "{:?}",
        id.rejected
    );
    assert!(id.mass_exponent_identified && id.speed_exponent_identified);
    assert!(id.notes.is_empty(), "{:?}", id.notes);
    assert!(
        (id.mass_exponent - 0.4).abs() < 0.03,
        "a = {}",
        id.mass_exponent
    );
    assert!(
        (id.speed_exponent + 0.2).abs() < 0.03,
        "b = {}",
        id.speed_exponent
    );
    let m_ref = geometric_mean(id.samples.iter().map(|s| s.effective_mass.unwrap()));
    let v_ref = geometric_mean(id.samples.iter().map(|s| -s.v_before));
    assert!((id.reference_mass - m_ref).abs() < 1e-12 * m_ref);
    assert!((id.reference_speed - v_ref).abs() < 1e-12 * v_ref);
    // T₀ against the oracle's own impact at the reference point, which is no calibration impact.
    let (_, peak, impulse) = collide(m_ref, v_ref, hertz);
    let t0 = impulse / peak;
    assert!(
        (id.effective_duration / t0 - 1.0).abs() < 0.02,
        "T₀ {} vs the oracle's {t0}",
        id.effective_duration
    );
    assert!(id.duration_fit_rms < 0.02, "rms {}", id.duration_fit_rms);
    // The controller's use of the map at masses between the calibration's (measured: +0.4 %),
    // where a constant T (the exponents dropped) misses by more than the tolerance.
    let material = id.material(0.0).unwrap();
    let constant = ImpactMaterial {
        mass_exponent: 0.0,
        speed_exponent: 0.0,
        ..material
    };
    for m in [4.7, 6.3, 7.9] {
        let (err, v) = force_reproduced(&material, hertz, m);
        check_inside(m, v);
        assert!(err.abs() < 0.03, "m = {m}: peak force off by {err:+.4}");
    }
    for m in [4.7, 7.9] {
        let (err, _) = force_reproduced(&constant, hertz, m);
        assert!(
            err.abs() > 0.03,
            "m = {m}: a constant T is off by only {err:+.4}"
        );
    }
}

/// Measured: a = 0.003 ± 0.007, b = −0.003 ± 0.004, T₀ +0.09 %, peak forces within 0.4 %.
#[test]
fn mass_normalised_impacts_give_zero_exponents() {
    let mut rng = Rng(5);
    let samples = calibration(&MASSES, &SPEEDS, mass_normalised, 0.005, &mut rng);
    let id = identify(&samples).unwrap();
    assert_eq!(id.impacts, 16, "{:?}", id.rejected);
    assert!(id.mass_exponent_identified && id.speed_exponent_identified);
    assert!(id.mass_exponent.abs() < 0.02, "a = {}", id.mass_exponent);
    assert!(id.speed_exponent.abs() < 0.02, "b = {}", id.speed_exponent);
    let (v_after, peak, impulse) = collide(6.0, 0.01, mass_normalised);
    let (e, t0) = (v_after / 0.01, impulse / peak);
    assert!(
        (id.effective_duration / t0 - 1.0).abs() < 0.02,
        "T₀ {} vs the oracle's {t0}",
        id.effective_duration
    );
    assert!(
        (id.restitution - e).abs() < 1e-6,
        "e {} vs {e}",
        id.restitution
    );
    let material = id.material(0.0).unwrap();
    for m in [4.7, 6.3, 7.9] {
        let (err, v) = force_reproduced(&material, mass_normalised, m);
        check_inside(m, v);
        assert!(err.abs() < 0.03, "m = {m}: peak force off by {err:+.4}");
    }
}

#[test]
fn one_mass_leaves_the_mass_exponent_unidentified() {
    let mut rng = Rng(3);
    let samples = calibration(&[6.0], &SPEEDS, hertz, 0.0, &mut rng);
    let id = identify(&samples).unwrap();
    assert!(!id.mass_exponent_identified && id.speed_exponent_identified);
    assert_eq!(id.mass_exponent, 0.0);
    assert_eq!(id.mass_exponent_std_error, None);
    assert!((id.reference_mass - 6.0).abs() < 1e-12);
    assert!(
        id.notes.len() == 1 && id.notes[0].contains("mass exponent not identified"),
        "{:?}",
        id.notes
    );
    assert!(
        (id.speed_exponent + 0.2).abs() < 0.03,
        "b = {}",
        id.speed_exponent
    );
    // Without the m_eff column the mass is unknown: m_ref = 1 kg, and the note says so.
    let unknown: Vec<ImpactSample> = samples
        .iter()
        .map(|s| ImpactSample {
            effective_mass: None,
            ..*s
        })
        .collect();
    let id = identify(&unknown).unwrap();
    assert!(!id.mass_exponent_identified && id.reference_mass == 1.0);
    assert!(id.notes[0].contains("m_eff"), "{:?}", id.notes);
}

/// Impacts that follow `T = T₀ (m/6)^a (v/0.01)^b` exactly, with e = 0.3, at every `(m, v)`.
fn power_law(points: &[(f64, f64)], a: f64, b: f64) -> Vec<ImpactSample> {
    points
        .iter()
        .map(|&(m, v)| {
            let impulse = 1.3 * m * v;
            let duration = 0.003 * (m / 6.0).powf(a) * (v / 0.01).powf(b);
            ImpactSample {
                v_before: -v,
                v_after: 0.3 * v,
                peak_force: impulse / duration,
                impulse,
                effective_mass: Some(m),
            }
        })
        .collect()
}

fn grid(masses: &[f64], speeds: &[f64]) -> Vec<(f64, f64)> {
    masses
        .iter()
        .flat_map(|&m| speeds.iter().map(move |&v| (m, v)))
        .collect()
}

#[test]
fn exponents_need_span_impacts_and_independent_regressors() {
    // Speeds 4 % apart cannot identify b: 0 and a note; a is still exact (a balanced grid).
    let id = identify(&power_law(&grid(&MASSES, &[0.01, 0.0104]), 0.4, -0.2)).unwrap();
    assert!(id.mass_exponent_identified && !id.speed_exponent_identified);
    assert!(
        (id.mass_exponent - 0.4).abs() < 1e-9,
        "a = {}",
        id.mass_exponent
    );
    assert_eq!(id.speed_exponent, 0.0);
    assert!(
        id.notes.len() == 1
            && id.notes[0].contains("speed exponent not identified")
            && id.notes[0].contains("1.04"),
        "{:?}",
        id.notes
    );
    // A ratio of exactly 1.1 is enough.
    let id = identify(&power_law(&grid(&MASSES, &[0.01, 0.011]), 0.4, -0.2)).unwrap();
    assert!(id.mass_exponent_identified && id.speed_exponent_identified);
    assert!(
        (id.speed_exponent + 0.2).abs() < 1e-9,
        "b = {}",
        id.speed_exponent
    );
    assert!(id.duration_fit_rms < 1e-12 && id.effective_duration_spread < 1e-12);
    // Two impacts cannot separate two exponents.
    let id = identify(&power_law(&[(4.0, 0.005), (8.0, 0.02)], 0.4, -0.2)).unwrap();
    assert!(!id.mass_exponent_identified && !id.speed_exponent_identified);
    assert!(id.notes[0].contains("3 or more"), "{:?}", id.notes);
    // At a fixed impulse v ∝ 1/m: mass and speed are collinear, neither exponent is identified,
    // and T₀ is the geometric mean of the T_i.
    let fixed_impulse: Vec<(f64, f64)> = MASSES.iter().map(|&m| (m, 0.05 / m)).collect();
    let samples = power_law(&fixed_impulse, 0.4, -0.2);
    let id = identify(&samples).unwrap();
    assert!(!id.mass_exponent_identified && !id.speed_exponent_identified);
    assert!(id.notes[0].contains("collinear"), "{:?}", id.notes);
    let t_geo = geometric_mean(samples.iter().map(|s| s.impulse / s.peak_force));
    assert!((id.effective_duration - t_geo).abs() < 1e-12 * t_geo);
    assert!(id.duration_fit_rms > 0.01, "the map misses the mass effect");
    // One impact: its own duration.
    let id = identify(&samples[..1]).unwrap();
    assert!(
        (id.effective_duration / (samples[0].impulse / samples[0].peak_force) - 1.0).abs() < 1e-12
    );
    assert_eq!((id.mass_exponent, id.speed_exponent), (0.0, 0.0));
}

#[test]
fn exponents_outside_the_materials_domain_are_errors() {
    let points = grid(&MASSES, &SPEEDS);
    let id = identify(&power_law(&points, 1.9, 0.45)).unwrap();
    assert!((id.mass_exponent - 1.9).abs() < 1e-9 && (id.speed_exponent - 0.45).abs() < 1e-9);
    id.material(0.0).unwrap();
    let msg = identify(&power_law(&points, 2.5, -0.2))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("identified mass exponent is 2.5") && msg.contains("[-2, 2]"),
        "{msg}"
    );
    let msg = identify(&power_law(&points, 0.4, 0.8))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("identified speed exponent is 0.8") && msg.contains("[-2, 0.5]"),
        "{msg}"
    );
    let msg = identify(&power_law(&points, 0.4, -2.3))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("identified speed exponent"), "{msg}");
}

#[test]
fn unknown_or_bad_effective_masses_are_rejected() {
    let mut samples = power_law(&grid(&MASSES, &SPEEDS), 0.4, -0.2);
    samples[2].effective_mass = None;
    samples[5].effective_mass = Some(0.0);
    samples[9].effective_mass = Some(-3.0);
    samples[12].effective_mass = Some(f64::NAN);
    let id = identify(&samples).unwrap();
    assert_eq!(id.impacts, 12, "{:?}", id.rejected);
    let reasons: Vec<&str> = id.rejected.iter().map(String::as_str).collect();
    assert!(
        reasons[0].starts_with("impact 3: effective mass unknown"),
        "{reasons:?}"
    );
    for (r, i) in reasons[1..].iter().zip([6, 10, 13]) {
        assert!(
            r.starts_with(&format!("impact {i}: effective mass")),
            "{reasons:?}"
        );
    }
    assert!((id.mass_exponent - 0.4).abs() < 1e-9);
}

#[test]
fn the_material_is_the_identification() {
    let id = identify(&power_law(&grid(&MASSES, &SPEEDS), 0.4, -0.2)).unwrap();
    // An exact fit (residuals of rounding size, MAD ≈ 0) rejects nothing; nor does a 0.5 %
    // difference among three impacts of which two agree exactly (MAD = 0).
    assert!(
        id.rejected.is_empty() && id.impacts == 16,
        "{:?}",
        id.rejected
    );
    let mut three = power_law(&[(6.0, 0.01); 3], 0.4, -0.2);
    three[2].peak_force /= 1.005;
    let id3 = identify(&three).unwrap();
    assert!(id3.rejected.is_empty(), "{:?}", id3.rejected);
    let t_geo = geometric_mean(three.iter().map(|s| s.impulse / s.peak_force));
    assert!((id3.effective_duration / t_geo - 1.0).abs() < 1e-12);
    let m = id.material(0.0).unwrap();
    assert_eq!(
        (
            m.restitution,
            m.effective_duration,
            m.mass_exponent,
            m.speed_exponent
        ),
        (
            id.restitution,
            id.effective_duration,
            id.mass_exponent,
            id.speed_exponent
        )
    );
    assert_eq!(
        (m.reference_mass, m.reference_speed),
        (id.reference_mass, id.reference_speed)
    );
    // The map's duration at every impact is the impact's own (the data are an exact power law).
    for s in &id.samples {
        let t = m.duration(s.effective_mass.unwrap(), -s.v_before);
        assert!((t / s.duration - 1.0).abs() < 1e-9, "{t} vs {}", s.duration);
    }
    // A restitution above 1 is no material.
    let mut bouncy = power_law(&grid(&MASSES, &SPEEDS), 0.4, -0.2);
    for s in &mut bouncy {
        s.v_after = -1.2 * s.v_before;
    }
    let msg = identify(&bouncy)
        .unwrap()
        .material(0.0)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("restitution"), "{msg}");
}

#[test]
fn logs_with_an_effective_mass_column_round_trip_through_extract_impacts() {
    let mut rng = Rng(13);
    let approaches: Vec<(f64, f64)> = [3.0, 4.5, 6.0]
        .iter()
        .flat_map(|&m| [0.06, 0.08, 0.1].map(|v| (m, v)))
        .collect();
    let b = simulate_bounces(&mut rng, &approaches);
    assert_eq!(b.first_contact.len(), approaches.len());
    let dir = std::env::temp_dir().join(format!("preimpact-identify-meff-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("log.csv");
    let mut text = String::from("t,v_n,f_n,m_eff\n");
    for j in 0..b.t.len() {
        text += &format!("{},{},{},{}\n", b.t[j], b.v_n[j], b.f_n[j], b.m_eff[j]);
    }
    std::fs::write(&log, text).unwrap();
    let ImpactFile::Log { t, v_n, f_n, m_eff } = read_impact_file(&log).unwrap() else {
        panic!("a log");
    };
    assert_eq!((&t, &v_n, &f_n), (&b.t, &b.v_n, &b.f_n));
    let m_eff = m_eff.expect("the m_eff column");
    assert_eq!(m_eff, b.m_eff);
    let samples = extract_impacts(&t, &v_n, &f_n, Some(&m_eff), &ExtractionSettings::default());
    assert_eq!(samples.len(), approaches.len(), "{samples:?}");
    for (s, &j) in samples.iter().zip(&b.first_contact) {
        // The value at the contact's first sample, not at its neighbours.
        assert_eq!(s.effective_mass, Some(b.m_eff[j]));
        assert_ne!(b.m_eff[j], b.m_eff[j - 1]);
    }
    // Without the column the masses are unknown, everything else is the same.
    let plain = extract_impacts(&t, &v_n, &f_n, None, &ExtractionSettings::default());
    for (p, s) in plain.iter().zip(&samples) {
        assert_eq!(p.effective_mass, None);
        assert_eq!(
            ImpactSample {
                effective_mass: s.effective_mass,
                ..*p
            },
            *s
        );
    }
    // The extracted impacts as a table with the column read back unchanged.
    let table = dir.join("table.csv");
    let mut text = String::from("v_before,v_after,peak_force,impulse,m_eff\n");
    for s in &samples {
        text += &format!(
            "{},{},{},{},{}\n",
            s.v_before,
            s.v_after,
            s.peak_force,
            s.impulse,
            s.effective_mass.unwrap()
        );
    }
    std::fs::write(&table, text).unwrap();
    assert_eq!(
        read_impact_file(&table).unwrap(),
        ImpactFile::Table(samples.clone())
    );
    // The map from the 1 kHz log against the map of the oracle's exact impacts, both through
    // eq. 10's impulse (1 + e) m |v⁻|: extraction under-reads some peaks and fits v⁻ from 1 kHz
    // samples (measured: a 0.309 vs 0.399, b −0.324 vs −0.310, T₀ within 1.5 %). This strongly
    // damped contact (e ≈ 0.3) is not Hertz's elastic one: its exponents differ from 0.4/−0.2.
    let id = identify(&samples).unwrap();
    let exact: Vec<ImpactSample> = approaches
        .iter()
        .zip(&b.truth)
        .map(|(&(m, v), &(e, duration))| ImpactSample {
            v_before: -v,
            v_after: e * v,
            peak_force: (1.0 + e) * m * v / duration,
            impulse: (1.0 + e) * m * v,
            effective_mass: Some(m),
        })
        .collect();
    let truth = identify(&exact).unwrap();
    println!(
        "a {} vs {}, b {} vs {}, T0 {} vs {}",
        id.mass_exponent,
        truth.mass_exponent,
        id.speed_exponent,
        truth.speed_exponent,
        id.effective_duration,
        truth.effective_duration
    );
    assert!(id.mass_exponent_identified && id.speed_exponent_identified);
    assert!(
        (id.mass_exponent - truth.mass_exponent).abs() < 0.12,
        "a {} vs {}",
        id.mass_exponent,
        truth.mass_exponent
    );
    assert!(
        (id.speed_exponent - truth.speed_exponent).abs() < 0.12,
        "b {} vs {}",
        id.speed_exponent,
        truth.speed_exponent
    );
    assert!(
        (id.effective_duration / truth.effective_duration - 1.0).abs() < 0.03,
        "T₀ {} vs {}",
        id.effective_duration,
        truth.effective_duration
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_effective_masses_name_the_line() {
    let dir = std::env::temp_dir().join(format!("preimpact-identify-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("bad.csv");
    for (header, good, bad_row) in [
        (
            "v_before,v_after,peak_force,impulse,m_eff",
            "-0.1,0.02,20,0.2,6",
            "-0.1,0.02,20,0.2,",
        ),
        ("t,v_n,f_n,m_eff", "0,0,0,6", "0.001,0,0,"),
    ] {
        for (value, needle) in [
            ("0", "effective mass 0 is not > 0 kg"),
            ("-2.5", "effective mass -2.5 is not > 0 kg"),
            ("NaN", "'NaN' is not a finite number"),
        ] {
            std::fs::write(&f, format!("{header}\n{good}\n{bad_row}{value}\n")).unwrap();
            let msg = read_impact_file(&f).unwrap_err().to_string();
            assert!(
                msg.contains(":3:") && msg.contains("'m_eff'") && msg.contains(needle),
                "{header} / {value}: {msg}"
            );
        }
        // A row without its m_eff field.
        let short = bad_row.trim_end_matches(',');
        std::fs::write(&f, format!("{header}\n{good}\n{short}\n")).unwrap();
        let msg = read_impact_file(&f).unwrap_err().to_string();
        let n = header.split(',').count();
        assert!(
            msg.contains(":3:") && msg.contains(&format!("expected {n} fields, got {}", n - 1)),
            "{header}: {msg}"
        );
    }
    // The column is only recognised last and by its name.
    std::fs::write(
        &f,
        "v_before,v_after,peak_force,impulse,mass\n-0.1,0.02,20,0.2,6\n",
    )
    .unwrap();
    let msg = read_impact_file(&f).unwrap_err().to_string();
    assert!(msg.contains(":1:") && msg.contains("[,m_eff]"), "{msg}");
    std::fs::remove_dir_all(&dir).unwrap();
}
