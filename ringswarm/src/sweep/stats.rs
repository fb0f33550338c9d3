//! Per-case statistics of a metric over seeds: mean, standard deviation, n and a seeded
//! percentile-bootstrap 95 % confidence interval of the mean.
use ringswarm_model::draw::{draw, Stream};
use serde::Serialize;

/// Bootstrap resamples per interval.
pub const RESAMPLES: usize = 2000;

/// What a case's values of one metric say.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stats {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (n − 1); 0 for one value.
    pub sd: f64,
    /// The 2.5 % and 97.5 % quantiles of the bootstrap distribution of the mean.
    pub ci_lo: f64,
    pub ci_hi: f64,
}

/// The statistics of the finite `values`; `None` when there are none. The bootstrap draws
/// come from the counter-based generator keyed by `seed` (a sweep's intervals are
/// reproducible), resample b's k-th index from key (b, k).
///
/// ```
/// # use ringswarm::sweep::stats::stats;
/// let s = stats(&[1.0, 2.0, 3.0, 4.0], 7).unwrap();
/// assert_eq!((s.n, s.mean), (4, 2.5));
/// assert!((s.sd - 1.2909944487358056).abs() < 1e-15);
/// assert!(s.ci_lo < 2.5 && 2.5 < s.ci_hi && s.ci_lo >= 1.0 && s.ci_hi <= 4.0);
/// ```
pub fn stats(values: &[f64], seed: u64) -> Option<Stats> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return None;
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    let sd = if n > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    let mut means: Vec<f64> = (0..RESAMPLES)
        .map(|b| {
            (0..n)
                .map(|k| {
                    let h = draw(seed, b as u32, 0, k as u64, Stream::Layout) as u128;
                    v[((h * n as u128) >> 64) as usize]
                })
                .sum::<f64>()
                / n as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let q = |p: f64| means[((p * (RESAMPLES - 1) as f64).round() as usize).min(RESAMPLES - 1)];
    Some(Stats {
        n,
        mean,
        sd,
        ci_lo: q(0.025),
        ci_hi: q(0.975),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_covers_the_mean_of_normal_samples_at_about_95_percent() {
        // 400 samples of n = 20 from N(0, 1) by Box-Muller on the counter-based draws
        let u = |i: u64| (draw(99, 1, 0, i, Stream::Loss) >> 11) as f64 / (1u64 << 53) as f64;
        let mut covered = 0;
        for s in 0..400u64 {
            let xs: Vec<f64> = (0..20u64)
                .map(|k| {
                    let (a, b) = (u(2 * (20 * s + k)), u(2 * (20 * s + k) + 1));
                    (-2.0 * (1.0 - a).ln()).sqrt() * (std::f64::consts::TAU * b).cos()
                })
                .collect();
            let st = stats(&xs, s).expect("values");
            if st.ci_lo <= 0.0 && 0.0 <= st.ci_hi {
                covered += 1;
            }
        }
        // the percentile bootstrap under-covers a little at n = 20: 0.90–0.97
        assert!((360..=388).contains(&covered), "{covered}/400");
    }

    #[test]
    fn one_value_and_none() {
        let s = stats(&[3.0, f64::NAN], 1).expect("one finite");
        assert_eq!(
            (s.n, s.mean, s.sd, s.ci_lo, s.ci_hi),
            (1, 3.0, 0.0, 3.0, 3.0)
        );
        assert!(stats(&[], 1).is_none());
        assert!(stats(&[f64::INFINITY], 1).is_none());
    }
}
