//! The NASA Task Load Index (Hart & Staveland 1988; the seed's ref. 10), scored as the instrument
//! defines it: six subscales rated 0–100, then the 15 pairwise comparisons of the subscales
//! ("which contributed more to the workload of this task?"); a subscale's weight is the number
//! of comparisons it won (0–5, the six summing to 15), and the overall workload is the weighted
//! mean `Σ weightᵢ · ratingᵢ / 15`. The raw TLX (the unweighted mean) is given beside it.
//!
//! Performance is rated from "perfect" (0) to "failure" (100), like the other subscales from low
//! to high workload, so every rating adds workload in the same direction.

/// The six subscales, in the instrument's order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Subscale {
    MentalDemand,
    PhysicalDemand,
    TemporalDemand,
    Performance,
    Effort,
    Frustration,
}

impl Subscale {
    pub const ALL: [Subscale; 6] = [
        Subscale::MentalDemand,
        Subscale::PhysicalDemand,
        Subscale::TemporalDemand,
        Subscale::Performance,
        Subscale::Effort,
        Subscale::Frustration,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    /// The name in tidy files (`mental_demand`, …).
    pub fn key(self) -> &'static str {
        match self {
            Subscale::MentalDemand => "mental_demand",
            Subscale::PhysicalDemand => "physical_demand",
            Subscale::TemporalDemand => "temporal_demand",
            Subscale::Performance => "performance",
            Subscale::Effort => "effort",
            Subscale::Frustration => "frustration",
        }
    }

    /// The form's title and question.
    pub fn question(self) -> (&'static str, &'static str) {
        match self {
            Subscale::MentalDemand => ("Mental demand", "How mentally demanding was the task?"),
            Subscale::PhysicalDemand => {
                ("Physical demand", "How physically demanding was the task?")
            }
            Subscale::TemporalDemand => {
                ("Temporal demand", "How hurried or rushed was the pace of the task?")
            }
            Subscale::Performance => (
                "Performance",
                "How successful were you in accomplishing what you were asked to do? (0: perfect, 100: failure)",
            ),
            Subscale::Effort => {
                ("Effort", "How hard did you have to work to accomplish your level of performance?")
            }
            Subscale::Frustration => (
                "Frustration",
                "How insecure, discouraged, irritated, stressed and annoyed were you?",
            ),
        }
    }
}

/// The 15 pairs, each once (every subscale against every other).
pub fn pairs() -> [(Subscale, Subscale); 15] {
    let mut out = [(Subscale::MentalDemand, Subscale::MentalDemand); 15];
    let mut k = 0;
    for i in 0..6 {
        for j in i + 1..6 {
            out[k] = (Subscale::ALL[i], Subscale::ALL[j]);
            k += 1;
        }
    }
    out
}

/// What is wrong with a filled-in form.
#[derive(Debug, Clone, PartialEq)]
pub enum TlxError {
    /// A rating outside 0–100 (or not a number).
    Rating { subscale: Subscale, value: f64 },
    /// Not one choice per pair.
    ChoiceCount(usize),
    /// The choice for pair `pair` is neither of its two subscales.
    Choice { pair: usize, chosen: Subscale },
}

impl std::fmt::Display for TlxError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TlxError::Rating { subscale, value } => {
                write!(f, "the {} rating must be 0 to 100 (it is {value})", subscale.key())
            }
            TlxError::ChoiceCount(n) => {
                write!(f, "the form needs one choice for each of the 15 pairs (it has {n})")
            }
            TlxError::Choice { pair, chosen } => {
                let (a, b) = pairs()[*pair];
                write!(f, "pair {} is {} or {}, not {}", pair + 1, a.key(), b.key(), chosen.key())
            }
        }
    }
}

impl std::error::Error for TlxError {}

/// A scored form.
#[derive(Debug, Clone, PartialEq)]
pub struct TlxScore {
    /// Per subscale, in [`Subscale::ALL`] order, 0–100.
    pub ratings: [f64; 6],
    /// Comparisons won, 0–5, summing to 15.
    pub weights: [u8; 6],
    /// `Σ weightᵢ · ratingᵢ / 15`, 0–100.
    pub weighted: f64,
    /// Mean of the ratings (the "raw TLX").
    pub raw: f64,
}

/// Scores a form: `ratings` per subscale and, for each of [`pairs`] in order, the subscale
/// chosen as the greater source of workload.
pub fn score(ratings: [f64; 6], choices: &[Subscale]) -> Result<TlxScore, TlxError> {
    for (s, &v) in Subscale::ALL.iter().zip(&ratings) {
        if !(v.is_finite() && (0.0..=100.0).contains(&v)) {
            return Err(TlxError::Rating { subscale: *s, value: v });
        }
    }
    if choices.len() != 15 {
        return Err(TlxError::ChoiceCount(choices.len()));
    }
    let mut weights = [0u8; 6];
    for (pair, (&(a, b), &chosen)) in pairs().iter().zip(choices).enumerate() {
        if chosen != a && chosen != b {
            return Err(TlxError::Choice { pair, chosen });
        }
        weights[chosen.index()] += 1;
    }
    let weighted = ratings.iter().zip(&weights).map(|(r, &w)| r * w as f64).sum::<f64>() / 15.0;
    let raw = ratings.iter().sum::<f64>() / 6.0;
    Ok(TlxScore { ratings, weights, weighted, raw })
}

#[cfg(test)]
mod tests {
    use super::Subscale::*;
    use super::*;

    #[test]
    fn fifteen_pairs_each_subscale_in_five() {
        let p = pairs();
        for s in Subscale::ALL {
            assert_eq!(p.iter().filter(|(a, b)| *a == s || *b == s).count(), 5);
        }
        for (i, x) in p.iter().enumerate() {
            assert_ne!(x.0, x.1);
            for y in &p[i + 1..] {
                let same = (x.0 == y.0 && x.1 == y.1) || (x.0 == y.1 && x.1 == y.0);
                assert!(!same, "{x:?} twice");
            }
        }
    }

    /// A worked example, computed by hand from the instrument's definition:
    ///
    /// ratings: mental 70, physical 20, temporal 55, performance 30, effort 65, frustration 40.
    /// choices: mental beats all five others (weight 5); effort beats physical, temporal,
    /// performance and frustration (4); temporal beats physical, performance, frustration (3);
    /// frustration beats physical and performance (2); performance beats physical (1); physical
    /// wins none (0). 5 + 4 + 3 + 2 + 1 + 0 = 15.
    /// weighted = (5·70 + 0·20 + 3·55 + 1·30 + 4·65 + 2·40) / 15
    ///          = (350 + 0 + 165 + 30 + 260 + 80) / 15 = 885 / 15 = 59.0
    /// raw      = (70 + 20 + 55 + 30 + 65 + 40) / 6 = 280 / 6 = 46.67
    #[test]
    fn the_worked_example() {
        let ratings = [70.0, 20.0, 55.0, 30.0, 65.0, 40.0];
        let rank = |s: Subscale| match s {
            MentalDemand => 5,
            Effort => 4,
            TemporalDemand => 3,
            Frustration => 2,
            Performance => 1,
            PhysicalDemand => 0,
        };
        let choices: Vec<Subscale> =
            pairs().iter().map(|&(a, b)| if rank(a) > rank(b) { a } else { b }).collect();
        let s = score(ratings, &choices).unwrap();
        assert_eq!(s.weights, [5, 0, 3, 1, 4, 2]);
        assert_eq!(s.weights.iter().map(|&w| w as u32).sum::<u32>(), 15);
        assert!((s.weighted - 59.0).abs() < 1e-12, "{}", s.weighted);
        assert!((s.raw - 280.0 / 6.0).abs() < 1e-12, "{}", s.raw);
    }

    #[test]
    fn equal_ratings_give_that_rating_whatever_the_weights() {
        let choices: Vec<Subscale> = pairs().iter().map(|p| p.1).collect();
        let s = score([42.0; 6], &choices).unwrap();
        assert!((s.weighted - 42.0).abs() < 1e-12 && (s.raw - 42.0).abs() < 1e-12);
    }

    #[test]
    fn bad_forms_say_what_is_wrong() {
        let ok: Vec<Subscale> = pairs().iter().map(|p| p.0).collect();
        let e = score([0.0, 0.0, 101.0, 0.0, 0.0, 0.0], &ok).unwrap_err();
        assert!(e.to_string().contains("temporal_demand"), "{e}");
        assert!(score([f64::NAN; 6], &ok).is_err());
        assert_eq!(score([0.0; 6], &ok[..14]).unwrap_err(), TlxError::ChoiceCount(14));
        let mut wrong = ok.clone();
        wrong[0] = Frustration; // pair 1 is mental vs physical
        let e = score([0.0; 6], &wrong).unwrap_err();
        assert!(e.to_string().contains("pair 1 is mental_demand or physical_demand"), "{e}");
    }
}
