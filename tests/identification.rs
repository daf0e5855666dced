//! Identification of the restitution coefficient and the effective contact duration
//! (force⇄impulse map) from impacts with known truth: a noisy table with outliers, and raw logs
//! of a simulated spring-damper contact under gravity, cut into impacts by `extract_impacts`.

use preimpact::impact::{
    extract_impacts, identify, read_impact_file, ExtractionSettings, ImpactFile, ImpactSample,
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
    });
    let id = identify(&samples).unwrap();
    assert_eq!(id.impacts, 60);
    assert_eq!(id.rejected.len(), 1, "{:?}", id.rejected);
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
    };
    assert!(identify(&[s]).is_err());
    assert!(identify(&[]).is_err());
}

/// A log `(t, v_n, f_n)` and the truth `(e, T_eff)` of each impact in it.
type Bounces = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<(f64, f64)>);

/// A tool of mass `m` driven onto a Hunt–Crossley surface (`f = k δ^1.5 (1 + 1.5 α δ̇)`, the usual
/// model of an impact: force continuous at touch-down, restitution `≈ 1 − α v`), integrated
/// finely. Throughout, the controller (gravity compensated) accelerates it gently by `a`, which a
/// plain average of the velocity would mistake for a speed change. Returns a jittery ~1 kHz log
/// with sensor noise and, per impact, the exact `(e, impulse / peak force)`, with e defined as
/// eq. 10 needs it: `v⁺ = v⁻ + P/m` for the contact impulse P, at the impact instant (the force
/// centroid), where `v⁻` is the velocity the free motion would have there.
fn simulate_bounces(rng: &mut Rng, v0s: &[f64]) -> Bounces {
    let (m, k, alpha, a) = (3.0, 1.0e7, 15.0, 0.5);
    let dt = 1e-6;
    let (mut t_log, mut v_log, mut f_log, mut truth) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut t = 0.0;
    for &v0 in v0s {
        // Start 40 ms before contact with the speed that reaches the surface at −v0.
        let (mut x, mut v) = (
            (v0 + a * 0.04) * 0.04 - 0.5 * a * 0.04 * 0.04,
            -v0 - a * 0.04,
        );
        let (mut in_contact, mut done) = (false, false);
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
                truth.push((-(v_minus + impulse / m) / v_minus, impulse / peak));
            }
            if in_contact {
                impulse += f * dt;
                moment += f * dt * t;
                peak = peak.max(f);
            }
            if t >= next_log {
                t_log.push(t);
                v_log.push(v + 1e-4 * rng.normal());
                f_log.push(f + 0.2 * rng.normal());
                next_log += 1e-3 * (1.0 + 0.1 * rng.uniform());
            }
            v += (f / m + a) * dt;
            x += v * dt;
            t += dt;
        }
        // The controller takes the tool away before the next approach.
        t += 0.05;
    }
    (t_log, v_log, f_log, truth)
}

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

#[test]
fn raw_logs_of_simulated_bounces_recover_truth() {
    let mut rng = Rng(7);
    let speeds = [0.08, 0.075, 0.085, 0.08, 0.078, 0.082, 0.079];
    let (t, v, f, truth) = simulate_bounces(&mut rng, &speeds);
    assert_eq!(truth.len(), speeds.len(), "each approach bounces once");
    let e_true = median(truth.iter().map(|x| x.0).collect());
    let t_true = median(truth.iter().map(|x| x.1).collect());
    let samples = extract_impacts(&t, &v, &f, &ExtractionSettings::default());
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
