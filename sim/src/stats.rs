//! The statistics every benchmark table uses: a rate's Wilson score interval
//! and the exact McNemar test of two variants flown on the same episodes and
//! seeds.

/// z for a two-sided 95 % interval.
const Z_95: f64 = 1.959_963_984_540_054;

/// The Wilson score 95 % interval of `successes` out of `n`, as fractions;
/// `(0, 1)` when `n` is 0 (nothing is known).
pub fn wilson_95(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (successes.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = Z_95 * Z_95;
    let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
    let half = Z_95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / (1.0 + z2 / n);
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// The two-sided exact McNemar p-value of paired outcomes: `b` pairs where
/// only the first variant succeeded, `c` where only the second did (the
/// concordant pairs carry no information). Under the null each discordant
/// pair goes either way with probability ½.
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let k = b.min(c);
    // P(X ≤ k) for X ~ Binomial(n, ½), summed in log space (n may be large).
    let ln_half_n = n as f64 * 0.5f64.ln();
    let mut ln_choose = 0.0; // ln C(n, 0)
    let mut tail = 0.0;
    for i in 0..=k {
        if i > 0 {
            ln_choose += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        tail += (ln_choose + ln_half_n).exp();
    }
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values() {
        // 69 of 100: 59.4 % – 77.2 % (R's `prop.test(69, 100, correct =
        // FALSE)`); 207 of 300: 63.6 % – 74.0 %.
        let (lo, hi) = wilson_95(69, 100);
        assert!(
            (lo - 0.5937).abs() < 5e-4 && (hi - 0.7722).abs() < 5e-4,
            "{lo} {hi}"
        );
        let (lo, hi) = wilson_95(207, 300);
        assert!(
            (lo - 0.6355).abs() < 5e-4 && (hi - 0.7397).abs() < 5e-4,
            "{lo} {hi}"
        );
        // The ends stay inside [0, 1] and are not degenerate.
        let (lo, hi) = wilson_95(0, 10);
        assert!(lo.abs() < 1e-12 && (hi - 0.2775).abs() < 5e-4, "{lo} {hi}");
        let (lo, hi) = wilson_95(10, 10);
        assert!(
            (lo - 0.7225).abs() < 5e-4 && (hi - 1.0).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(wilson_95(0, 0), (0.0, 1.0));
    }

    #[test]
    fn mcnemar_is_the_two_sided_binomial_tail() {
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert_eq!(mcnemar_exact(3, 3), 1.0);
        // 0 of 6 discordant one way: 2 · ½⁶ = 0.03125.
        assert!((mcnemar_exact(0, 6) - 0.03125).abs() < 1e-12);
        assert!((mcnemar_exact(6, 0) - 0.03125).abs() < 1e-12);
        // 2 against 10: 2 · P(X ≤ 2 | n = 12) = 2 · 79 / 4096.
        assert!((mcnemar_exact(2, 10) - 158.0 / 4096.0).abs() < 1e-12);
        // Large counts neither overflow nor lose the tail.
        let p = mcnemar_exact(400, 600);
        assert!(p > 0.0 && p < 1e-9, "{p}");
    }
}
