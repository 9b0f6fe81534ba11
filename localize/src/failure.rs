//! Why a frame got no prediction, and the short form predictions files hold.

use serde::{Deserialize, Serialize};

/// Why a frame got no prediction.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FailureReason {
    /// The detector found no keypoints.
    NoKeypoints,
    /// Detection or description failed (a model did not run).
    ExtractionFailed {
        /// The error.
        reason: String,
    },
    /// Fewer filtered matches than RANSAC's minimal sample.
    TooFewMatches {
        /// Needed.
        required: usize,
        /// Found.
        actual: usize,
    },
    /// RANSAC found no model.
    RansacFailed,
    /// The refit has fewer inliers than [`EstimateConfig::min_inliers`](crate::EstimateConfig::min_inliers).
    TooFewInliers {
        /// Needed ([`EstimateConfig::min_inliers`](crate::EstimateConfig::min_inliers)).
        required: usize,
        /// RANSAC's inliers.
        actual: usize,
    },
}

impl FailureReason {
    /// The short form predictions files hold: `no-keypoints`, `extraction-failed`,
    /// `too-few-matches(ACTUAL<REQUIRED)`, `ransac-failed`, `too-few-inliers(ACTUAL<REQUIRED)`.
    /// An extraction error's message is not part of it.
    pub fn code(&self) -> String {
        match self {
            FailureReason::NoKeypoints => "no-keypoints".into(),
            FailureReason::ExtractionFailed { .. } => "extraction-failed".into(),
            FailureReason::TooFewMatches { required, actual } => {
                format!("too-few-matches({actual}<{required})")
            }
            FailureReason::RansacFailed => "ransac-failed".into(),
            FailureReason::TooFewInliers { required, actual } => {
                format!("too-few-inliers({actual}<{required})")
            }
        }
    }

    /// Reads [`FailureReason::code`] back (an extraction failure with an empty message);
    /// `None` for anything else.
    pub fn from_code(code: &str) -> Option<Self> {
        let counts = |rest: &str| -> Option<(usize, usize)> {
            let (actual, required) = rest.strip_prefix('(')?.strip_suffix(')')?.split_once('<')?;
            Some((actual.parse().ok()?, required.parse().ok()?))
        };
        Some(match code {
            "no-keypoints" => FailureReason::NoKeypoints,
            "extraction-failed" => FailureReason::ExtractionFailed { reason: String::new() },
            "ransac-failed" => FailureReason::RansacFailed,
            _ => {
                if let Some(rest) = code.strip_prefix("too-few-matches") {
                    let (actual, required) = counts(rest)?;
                    FailureReason::TooFewMatches { required, actual }
                } else {
                    let (actual, required) = counts(code.strip_prefix("too-few-inliers")?)?;
                    FailureReason::TooFewInliers { required, actual }
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failure_codes_read_back() {
        let all = [
            FailureReason::NoKeypoints,
            FailureReason::ExtractionFailed { reason: String::new() },
            FailureReason::TooFewMatches { required: 3, actual: 0 },
            FailureReason::RansacFailed,
            FailureReason::TooFewInliers { required: 12, actual: 7 },
        ];
        for f in all {
            assert_eq!(FailureReason::from_code(&f.code()), Some(f.clone()), "{}", f.code());
        }
        for bad in
            ["", "ransac", "too-few-matches", "too-few-matches(3)", "too-few-inliers(a<b)", "no-keypoints "]
        {
            assert_eq!(FailureReason::from_code(bad), None, "{bad}");
        }
    }
}
