//! Confidence intervals of the robustness study: the Wilson score interval
//! of a rate and the Student t interval of a mean, both at 95%.

/// The standard normal's 97.5% quantile (two-sided 95%).
pub const Z_975: f64 = 1.959_963_984_540_054;

/// Student t 97.5% quantiles for 1..=30 degrees of freedom.
const T_975: [f64; 30] = [
    12.706_204_736,
    4.302_652_730,
    3.182_446_305,
    2.776_445_105,
    2.570_581_836,
    2.446_911_851,
    2.364_624_252,
    2.306_004_135,
    2.262_157_163,
    2.228_138_852,
    2.200_985_160,
    2.178_812_830,
    2.160_368_656,
    2.144_786_688,
    2.131_449_546,
    2.119_905_299,
    2.109_815_578,
    2.100_922_040,
    2.093_024_054,
    2.085_963_447,
    2.079_613_845,
    2.073_873_068,
    2.068_657_610,
    2.063_898_562,
    2.059_538_553,
    2.055_529_439,
    2.051_830_516,
    2.048_407_142,
    2.045_229_642,
    2.042_272_456,
];

/// The 97.5% quantile of Student's t with `df` degrees of freedom (the
/// half-width factor of a two-sided 95% interval); `None` for `df` 0. A
/// table up to 30, then the Cornish-Fisher expansion about the normal
/// quantile (Abramowitz and Stegun 26.7.5), whose terms up to `1/df^4` are
/// within 1e-7 of the exact value from 30 on.
pub fn t_quantile_975(df: usize) -> Option<f64> {
    match df {
        0 => None,
        1..=30 => Some(T_975[df - 1]),
        _ => {
            let (z, n) = (Z_975, df as f64);
            let z2 = z * z;
            let g1 = (z2 + 1.0) * z / 4.0;
            let g2 = ((5.0 * z2 + 16.0) * z2 + 3.0) * z / 96.0;
            let g3 = (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) * z / 384.0;
            let g4 =
                ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) * z / 92160.0;
            Some(z + g1 / n + g2 / (n * n) + g3 / n.powi(3) + g4 / n.powi(4))
        }
    }
}

/// A two-sided 95% interval `[lo, hi]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// The Wilson score interval of `successes` out of `trials` at 95%: the
/// rates `p` whose normal-approximation test does not reject `successes /
/// trials`. Unlike the plain `p +- z sqrt(p (1 - p) / n)` it stays inside
/// [0, 1] and is not empty at 0 or `n` successes. `None` without trials.
pub fn wilson_95(successes: usize, trials: usize) -> Option<Interval> {
    if trials == 0 || successes > trials {
        return None;
    }
    let n = trials as f64;
    let p = successes as f64 / n;
    let z2 = Z_975 * Z_975;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z_975 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 and n successes the ends are exactly 0 and 1; rounding would
    // leave them a few ulps inside.
    Some(Interval {
        lo: if successes == 0 {
            0.0
        } else {
            (centre - half).max(0.0)
        },
        hi: if successes == trials {
            1.0
        } else {
            (centre + half).min(1.0)
        },
    })
}

/// A sample mean with the half-width of its 95% Student t interval,
/// `t_{0.975, n-1} s / sqrt(n)` (`s` the sample standard deviation); the
/// half-width is `None` for fewer than two values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeanCi {
    /// The sample mean.
    pub mean: f64,
    /// Half-width of the 95% interval.
    pub half_width: Option<f64>,
}

/// The mean of `values` with its 95% t interval; `None` if empty.
pub fn mean_ci_95(values: &[f64]) -> Option<MeanCi> {
    if values.is_empty() {
        return None;
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let half_width = t_quantile_975(values.len() - 1).map(|t| {
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        t * (var / n).sqrt()
    });
    Some(MeanCi { mean, half_width })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_published_tables() {
        // Rounded values of the standard tables (e.g. NIST/SEMATECH e-Handbook, 1.3.6.7.2).
        for (df, t) in [
            (1, 12.706),
            (2, 4.303),
            (5, 2.571),
            (10, 2.228),
            (20, 2.086),
            (30, 2.042),
            (40, 2.021),
            (60, 2.000),
            (100, 1.984),
            (120, 1.980),
        ] {
            let q = t_quantile_975(df).unwrap();
            assert!((q - t).abs() < 6e-4, "df {df}: {q} vs {t}");
        }
        assert_eq!(t_quantile_975(0), None);
        assert!((t_quantile_975(1_000_000).unwrap() - Z_975).abs() < 1e-5);
    }

    #[test]
    fn the_series_continues_the_table() {
        // At 30 both are available: the expansion is already accurate there.
        let (z, n) = (Z_975, 30.0);
        let z2 = z * z;
        let series = z
            + (z2 + 1.0) * z / 4.0 / n
            + ((5.0 * z2 + 16.0) * z2 + 3.0) * z / 96.0 / (n * n)
            + (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) * z / 384.0 / n.powi(3)
            + ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) * z
                / 92160.0
                / n.powi(4);
        assert!((series - T_975[29]).abs() < 1e-5, "{series}");
        // Decreasing towards the normal quantile.
        let qs: Vec<f64> = (1..200).map(|d| t_quantile_975(d).unwrap()).collect();
        assert!(qs.windows(2).all(|w| w[1] < w[0]));
        assert!(qs.iter().all(|&q| q > Z_975));
        // 40 degrees of freedom, exact value 2.0210754.
        assert!((t_quantile_975(40).unwrap() - 2.021_075_4).abs() < 1e-6);
    }

    #[test]
    fn wilson_intervals_match_known_values() {
        let w = wilson_95(10, 10).unwrap();
        assert!((w.lo - 0.7225).abs() < 1e-4 && w.hi == 1.0, "{w:?}");
        let w = wilson_95(5, 10).unwrap();
        assert!((w.lo - 0.2366).abs() < 1e-4 && (w.hi - 0.7634).abs() < 1e-4);
        let w = wilson_95(0, 20).unwrap();
        assert!(w.lo == 0.0 && (w.hi - 0.1611).abs() < 1e-4, "{w:?}");
        let w = wilson_95(1, 20).unwrap();
        assert!(
            (w.lo - 0.0089).abs() < 1e-4 && (w.hi - 0.2361).abs() < 1e-4,
            "{w:?}"
        );
        assert_eq!(wilson_95(0, 0), None);
        assert_eq!(wilson_95(3, 2), None);
    }

    #[test]
    fn mean_intervals() {
        assert_eq!(mean_ci_95(&[]), None);
        assert_eq!(
            mean_ci_95(&[2.0]),
            Some(MeanCi {
                mean: 2.0,
                half_width: None
            })
        );
        // Two values 0 and 2: mean 1, s = sqrt(2), half-width 12.706 * sqrt(2) / sqrt(2).
        let m = mean_ci_95(&[0.0, 2.0]).unwrap();
        assert!((m.mean - 1.0).abs() < 1e-12);
        assert!((m.half_width.unwrap() - 12.706_204_736).abs() < 1e-9);
    }
}
