//! The paper's bin-picking table over many episodes: grasps, incorrect insertions, failures and
//! the grasps split into inserts / aligns / flips, per strategy, with the rate of incorrect
//! insertions and its exact interval.

use opde_eval::{clopper_pearson_lower, clopper_pearson_upper};
use serde::{Deserialize, Serialize};

use crate::cell::{Episode, Stop};

/// Mean and range of a count over episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub total: usize,
    pub mean: f64,
    pub min: usize,
    pub max: usize,
}

impl Spread {
    fn of(values: impl Iterator<Item = usize> + Clone) -> Self {
        let n = values.clone().count().max(1);
        let total: usize = values.clone().sum();
        Self {
            total,
            mean: total as f64 / n as f64,
            min: values.clone().min().unwrap_or(0),
            max: values.max().unwrap_or(0),
        }
    }

    fn cell(&self) -> String {
        if self.min == self.max {
            format!("{:.1}", self.mean)
        } else {
            format!("{:.1} ({}–{})", self.mean, self.min, self.max)
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub strategy: String,
    pub episodes: usize,
    /// Episodes that made all K correct insertions.
    pub done: usize,
    pub grasps: Spread,
    pub correct: Spread,
    pub incorrect: Spread,
    pub failures: Spread,
    pub inserts: Spread,
    pub aligns: Spread,
    /// Placements of parts whose reflection was certain, decided face up.
    pub align_reflections: Spread,
    /// Placements of parts stood on their likelier end.
    pub places: Spread,
    pub flips: Spread,
    /// Certain parts below the recheck level or seen too little, set down on the open floor to be
    /// looked at again.
    pub rechecks: Spread,
    pub caught: Spread,
    /// Incorrect insertions over all insertions, with the two-sided 95 % Clopper–Pearson
    /// interval (`None` without insertions).
    pub incorrect_rate: Option<(f64, f64, f64)>,
}

impl Summary {
    pub fn of(strategy: &str, episodes: &[Episode]) -> Self {
        let eps = episodes.iter();
        let incorrect = Spread::of(eps.clone().map(|e| e.incorrect));
        let correct = Spread::of(eps.clone().map(|e| e.correct));
        let n = incorrect.total + correct.total;
        Self {
            strategy: strategy.into(),
            episodes: episodes.len(),
            done: episodes.iter().filter(|e| e.stop == Stop::Done).count(),
            grasps: Spread::of(eps.clone().map(|e| e.grasps)),
            correct,
            incorrect,
            failures: Spread::of(eps.clone().map(|e| e.failures)),
            inserts: Spread::of(eps.clone().map(|e| e.inserts)),
            aligns: Spread::of(eps.clone().map(|e| e.aligns)),
            align_reflections: Spread::of(eps.clone().map(|e| e.align_reflections)),
            places: Spread::of(eps.clone().map(|e| e.places)),
            flips: Spread::of(eps.clone().map(|e| e.flips)),
            rechecks: Spread::of(eps.clone().map(|e| e.rechecks)),
            caught: Spread::of(eps.map(|e| e.caught)),
            incorrect_rate: (n > 0).then(|| {
                let k = incorrect.total;
                (
                    k as f64 / n as f64,
                    clopper_pearson_lower(k, n, 0.025),
                    clopper_pearson_upper(k, n, 0.025),
                )
            }),
        }
    }

    /// The Markdown header of [`Summary::markdown_row`].
    pub fn markdown_header() -> String {
        "| strategy | episodes reaching K | grasps | incorrect insertions | failures | inserts | aligns | aligns on reflection | places | rechecks | flips | caught in hand | incorrect / insertions (95 % CI) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|".into()
    }

    /// One row: per-episode mean (range) of each count, and the pooled rate.
    pub fn markdown_row(&self) -> String {
        let rate = self
            .incorrect_rate
            .map_or("– (no insertion)".into(), |(r, lo, hi)| {
                format!(
                    "{} / {} = {:.1} % ({:.1}–{:.1} %)",
                    self.incorrect.total,
                    self.incorrect.total + self.correct.total,
                    100.0 * r,
                    100.0 * lo,
                    100.0 * hi
                )
            });
        format!(
            "| {} | {} of {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            self.strategy,
            self.done,
            self.episodes,
            self.grasps.cell(),
            self.incorrect.cell(),
            self.failures.cell(),
            self.inserts.cell(),
            self.aligns.cell(),
            self.align_reflections.cell(),
            self.places.cell(),
            self.rechecks.cell(),
            self.flips.cell(),
            self.caught.cell(),
            rate
        )
    }
}

/// The exact two-sided binomial test: the probability, under Binom(n, p), of a count no more
/// likely than `k` (the sum of the probabilities of all counts whose probability is at most
/// that of `k`).
pub fn binomial_two_sided(k: usize, n: usize, p: f64) -> f64 {
    if n == 0 {
        return 1.0;
    }
    let ln_pmf = |i: usize| {
        let ln_choose: f64 = (1..=i).map(|j| ((n - i + j) as f64 / j as f64).ln()).sum();
        let a = if i == 0 { 0.0 } else { i as f64 * p.ln() };
        let b = if i == n {
            0.0
        } else {
            (n - i) as f64 * (1.0 - p).ln()
        };
        ln_choose + a + b
    };
    let at = ln_pmf(k);
    // A relative tolerance, as R's binom.test uses, so ties in floating point count as equal.
    let total: f64 = (0..=n)
        .map(ln_pmf)
        .filter(|&l| l <= at + 1e-7)
        .map(f64::exp)
        .sum();
    total.min(1.0)
}
