//! Shared by the benchmarks: per-call percentiles over batches, printed as one line.

use std::time::Instant;

/// Runs `op(k)` for a warm-up, then `samples` batches of `batch` calls; prints and returns the
/// per-call p50 and p99 in microseconds.
pub fn percentiles(name: &str, batch: usize, samples: usize, op: impl FnMut(usize)) -> (f64, f64) {
    let warm_up = (samples * batch / 10).clamp(100, 5000);
    percentiles_after(name, warm_up, batch, samples, op)
}

/// [`percentiles`] after `warm_up` calls instead of its default (at least 100), for operations
/// that take milliseconds.
#[allow(dead_code)] // reason: only the hqp bench times operations that slow
pub fn percentiles_after(
    name: &str,
    warm_up: usize,
    batch: usize,
    samples: usize,
    mut op: impl FnMut(usize),
) -> (f64, f64) {
    for k in 0..warm_up {
        op(k);
    }
    let mut times = Vec::with_capacity(samples);
    for s in 0..samples {
        let t0 = Instant::now();
        for k in 0..batch {
            op(s * batch + k);
        }
        times.push(t0.elapsed().as_secs_f64() * 1e6 / batch as f64);
    }
    times.sort_by(f64::total_cmp);
    let p = |x: f64| times[((times.len() - 1) as f64 * x) as usize];
    let (p50, p99) = (p(0.5), p(0.99));
    println!("{name:<36} p50 {p50:>9.3} µs   p99 {p99:>9.3} µs   (per call, batches of {batch})");
    (p50, p99)
}
