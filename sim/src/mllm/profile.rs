//! Model profiles: who the simulated model pretends to be, how it writes
//! coordinates, and the error and latency rates it is calibrated to.
//!
//! Targets come from the paper: table *grounding* (Fly0 full, the
//! Qwen2.5-VL-32B backbone: point accuracy 86.4 % at 20 px, mean pixel error
//! 16.9 px, recall 92.7 % at 50 px, invalid output 1.2 %, ambiguity failure
//! 6.1 %) and table *MLLM
//! backbone* (2D accuracy, ambiguous-target accuracy and mean latency per
//! model). Where the paper is silent the choices are written down here:
//!
//! * **P95 latency** is only given for the 32B model (931 ms at a 612 ms
//!   mean); every other profile keeps the same P95/mean ratio (1.52).
//! * **Wrong instance** in repeated scenes scales with the paper's
//!   *ambiguous accuracy* gap: `6.1 % × (100 − amb) / (100 − 82.4)`. The
//!   segmenter's own picks take another instance in 3.2 % of repeated
//!   frames ([`SEGMENTER_WRONG_INSTANCE`]), so a profile draws the rest. A
//!   draw takes the runner-up of the clause's ranking (the second from the
//!   left for "the leftmost"), and only where the segmenter sees more than
//!   one instance of the class, so about 0.45 of a draw shows in the
//!   measured rate ([`DRAW_GAIN`]) and the draw rate is the missing rate
//!   over that: 6.4 % for the 32B, 11.3 % for the 7B, 13.8 % for the 3B,
//!   4.3–5.0 % for the proprietary models.
//! * **Invalid output** for the models without a figure: 2.0 % (7B),
//!   3.0 % (3B), 0.8 % (proprietary), a smaller model following the format
//!   less reliably.
//! * **Point noise** `point_sigma_px` is the σ of an isotropic Gaussian
//!   added to the segmenter's representative point, tuned with the
//!   `calibrate_sweep` example together with the segmenter's own errors
//!   and the wrong instances: 3 px for the 32B (87.8 % against 86.4; the
//!   mean error is its gap, and more noise adds to it), 5.5 px for the 7B
//!   (82.4 % against 82.1), 7 px for the 3B (79.3 % against 79.4), 2–2.5 px
//!   for the proprietary models (not re-measured since the segmenter
//!   reached 88 %). All with `calibrate_sweep PROFILE 1000 0 own SIGMA`
//!   (second session of 2026-12-22).

use std::fmt;

/// How a model family writes coordinates (what `fly0-cloud`'s
/// `CoordinateProfile::detect` expects from the model name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Convention {
    /// Absolute pixels of the image after Qwen2.5-VL's resize to multiples
    /// of 28 (the 896×896 grounding image is not resized).
    QwenPixels,
    /// Pixels of the image as sent (GPT, Claude).
    Pixels,
    /// `[x, y]` in 0–1000 (MiniCPM-V, InternVL, Qwen2-VL, Qwen3-VL).
    Norm1000,
    /// `[y, x]` in 0–1000, boxes `[ymin, xmin, ymax, xmax]` (Gemini).
    Norm1000Yx,
}

/// How the model counts image tokens in `usage.prompt_tokens`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageTokens {
    /// One token per 28×28 patch (Qwen2.5-VL, MiniCPM-V style).
    Patch28,
    /// 85 + 170 per 512-px tile (OpenAI's published rule).
    Tiles512,
    /// `width · height / 750` (Anthropic's published rule).
    PerArea750,
    /// A fixed 258 tokens per image (Gemini's published rule).
    Fixed258,
}

/// The paper's figures a profile is calibrated to (what `calibrate`
/// prints beside the measured values). `None` where the paper gives none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// Point accuracy within 20 px (fraction).
    pub point_acc_20px: f64,
    /// Mean pixel error (px).
    pub mean_pixel_error_px: Option<f64>,
    /// Answers within 50 px (fraction).
    pub recall_50px: Option<f64>,
    /// Invalid output rate (fraction).
    pub invalid_rate: Option<f64>,
    /// Wrong instance when the class repeats in the image (fraction).
    pub wrong_instance_rate: f64,
    /// Mean latency (ms).
    pub latency_mean_ms: f64,
    /// 95th percentile latency (ms).
    pub latency_p95_ms: Option<f64>,
}

/// One simulated model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Profile {
    /// Short profile name (`qwen2.5-vl-32b`).
    pub name: &'static str,
    /// The model name the server reports and requests must use.
    pub model: &'static str,
    /// Coordinate convention of its answers.
    pub convention: Convention,
    /// Image token rule for `usage`.
    pub image_tokens: ImageTokens,
    /// σ of the Gaussian point noise (px).
    pub point_sigma_px: f64,
    /// Relative jitter of each box side (fraction of the side).
    pub box_jitter: f64,
    /// Rate of answers the contract parser rejects, in `json_schema` mode;
    /// `json_object` doubles it and no `response_format` quadruples it.
    pub invalid_rate: f64,
    /// Rate of picking another instance of the class when it repeats, on
    /// top of the segmenter's own wrong picks.
    pub wrong_instance_rate: f64,
    /// Confidence of an unambiguous, large, fully visible referent.
    pub base_confidence: f64,
    /// Mean latency (ms) of the log-normal latency model.
    pub latency_mean_ms: f64,
    /// P95 latency (ms) of the log-normal latency model.
    pub latency_p95_ms: f64,
    /// Answers wrapped in a ```json fence when no `response_format` is
    /// given (a habit of the Qwen family; the parser accepts it).
    pub fence_rate: f64,
    /// What the paper reports.
    pub targets: Targets,
}

/// P95/mean of the one model with both figures (931 / 612).
const P95_OVER_MEAN: f64 = 931.0 / 612.0;

/// `6.1 % × (100 − amb) / (100 − 82.4)`, the scaling rule above.
fn wrong_instance(ambiguous_acc_pct: f64) -> f64 {
    0.061 * (100.0 - ambiguous_acc_pct) / (100.0 - 82.4)
}

/// How often the segmenter alone takes another instance of a repeated
/// class: `fly0-sim calibrate --frames 1000 --seed 0` with no draws
/// (`calibrate_sweep qwen2.5-vl-32b 1000 0 0 3`, second session of
/// 2026-12-22; 3.6 % in the first).
const SEGMENTER_WRONG_INSTANCE: f64 = 0.032;

/// Measured wrong-instance rate gained per draw (`calibrate_sweep
/// qwen2.5-vl-32b 1000 0 DRAWS 3`): draws at 6.4 % and 7.4 % took it from
/// 3.2 % to 5.7 % and 6.5 % (0.39 and 0.45; second session of 2026-12-22);
/// with the segmenter of the first session, draws at 5 % and 8.3 % took it
/// from 3.6 % to 5.1 % and 7.7 % (0.44), draws at 15.6 % for the 7B to
/// 10.8 % (0.46). Over some 500 repeated frames a rate's standard error
/// is about 1 %, so the spread is noise.
const DRAW_GAIN: f64 = 0.45;

/// The wrong-instance draws on top of the segmenter's own: what the
/// segmenter leaves of the profile's rate, over the gain of a draw.
fn wrong_instance_draws(ambiguous_acc_pct: f64) -> f64 {
    ((wrong_instance(ambiguous_acc_pct) - SEGMENTER_WRONG_INSTANCE) / DRAW_GAIN).max(0.0)
}

/// Every profile, the default first.
pub const NAMES: [&str; 6] = [
    "qwen2.5-vl-32b",
    "qwen2.5-vl-7b",
    "minicpm-v-3b",
    "gpt-5",
    "gemini-3-pro",
    "claude-3.7-sonnet",
];

#[allow(clippy::too_many_arguments)]
fn profile(
    name: &'static str,
    model: &'static str,
    convention: Convention,
    image_tokens: ImageTokens,
    acc_pct: f64,
    ambiguous_acc_pct: f64,
    invalid_rate: f64,
    latency_mean_ms: f64,
    point_sigma_px: f64,
) -> Profile {
    let qwen32 = name == "qwen2.5-vl-32b";
    Profile {
        name,
        model,
        convention,
        image_tokens,
        point_sigma_px,
        box_jitter: 0.04,
        invalid_rate,
        wrong_instance_rate: wrong_instance_draws(ambiguous_acc_pct),
        base_confidence: 0.55 + 0.4 * acc_pct / 100.0,
        latency_mean_ms,
        latency_p95_ms: latency_mean_ms * P95_OVER_MEAN,
        fence_rate: if matches!(convention, Convention::QwenPixels) {
            0.4
        } else {
            0.1
        },
        targets: Targets {
            point_acc_20px: acc_pct / 100.0,
            mean_pixel_error_px: qwen32.then_some(16.9),
            recall_50px: qwen32.then_some(0.927),
            invalid_rate: qwen32.then_some(0.012),
            wrong_instance_rate: wrong_instance(ambiguous_acc_pct),
            latency_mean_ms,
            latency_p95_ms: qwen32.then_some(931.0),
        },
    }
}

impl Profile {
    /// The default: a Qwen2.5-VL-32B-like model.
    pub fn default_profile() -> Profile {
        let [default, ..] = Profile::all();
        default
    }

    /// The profile of that name ([`NAMES`]), or of that model name.
    pub fn by_name(name: &str) -> Option<Profile> {
        Profile::all()
            .into_iter()
            .find(|p| p.name == name || p.model.eq_ignore_ascii_case(name))
    }

    /// Every profile, in [`NAMES`] order.
    pub fn all() -> [Profile; 6] {
        [
            profile(
                "qwen2.5-vl-32b",
                "Qwen/Qwen2.5-VL-32B-Instruct",
                Convention::QwenPixels,
                ImageTokens::Patch28,
                86.4,
                82.4,
                0.012,
                612.0,
                3.0,
            ),
            profile(
                "qwen2.5-vl-7b",
                "Qwen/Qwen2.5-VL-7B-Instruct",
                Convention::QwenPixels,
                ImageTokens::Patch28,
                82.1,
                76.1,
                0.02,
                318.0,
                5.5,
            ),
            profile(
                "minicpm-v-3b",
                "openbmb/MiniCPM-V-3B",
                Convention::Norm1000,
                ImageTokens::Patch28,
                79.4,
                72.9,
                0.03,
                284.0,
                7.0,
            ),
            profile(
                "gpt-5",
                "gpt-5",
                Convention::Pixels,
                ImageTokens::Tiles512,
                87.2,
                84.9,
                0.008,
                1280.0,
                2.2,
            ),
            profile(
                "gemini-3-pro",
                "gemini-3-pro-preview",
                Convention::Norm1000Yx,
                ImageTokens::Fixed258,
                87.6,
                85.2,
                0.008,
                1420.0,
                2.0,
            ),
            profile(
                "claude-3.7-sonnet",
                "claude-3-7-sonnet-20250219",
                Convention::Pixels,
                ImageTokens::PerArea750,
                86.9,
                84.3,
                0.008,
                1185.0,
                2.5,
            ),
        ]
    }

    /// The log-normal `(μ, σ)` (of ln ms) with this profile's mean and P95:
    /// mean = e^(μ+σ²/2), P95 = e^(μ+1.645σ), solved for σ (the smaller
    /// root, the one with a finite tail).
    pub fn latency_log_normal(&self) -> (f64, f64) {
        let z95 = 1.644_853_6;
        let mean = self.latency_mean_ms.max(1e-3);
        let ratio = (self.latency_p95_ms / mean).max(1.0);
        // σ²/2 − z σ + ln(ratio) = 0.
        let disc = (z95 * z95 - 2.0 * ratio.ln()).max(0.0);
        let sigma = z95 - disc.sqrt();
        (mean.ln() - sigma * sigma / 2.0, sigma)
    }
}

impl fmt::Display for Profile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.name, self.model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fly0_cloud::profile::{CoordinateProfile, QwenResize};

    #[test]
    fn every_name_resolves_and_the_cloud_detects_its_convention() {
        for name in NAMES {
            let p = Profile::by_name(name).expect("profile");
            assert_eq!(p.name, name);
            assert_eq!(Profile::by_name(p.model), Some(p));
            let detected = CoordinateProfile::detect(p.model, QwenResize::QWEN2_5_VL).name();
            let expected = match p.convention {
                Convention::QwenPixels => "qwen2.5-vl",
                Convention::Pixels => "pixels",
                Convention::Norm1000 => "norm1000",
                Convention::Norm1000Yx => "norm1000-yx",
            };
            assert_eq!(detected, expected, "{name}");
        }
        assert!(Profile::by_name("llama").is_none());
        assert_eq!(Profile::default_profile().name, "qwen2.5-vl-32b");
    }

    #[test]
    fn log_normal_has_the_profile_mean_and_p95() {
        let p = Profile::default_profile();
        let (mu, sigma) = p.latency_log_normal();
        let mean = (mu + sigma * sigma / 2.0).exp();
        let p95 = (mu + 1.644_853_6 * sigma).exp();
        assert!((mean - 612.0).abs() < 1e-6, "{mean}");
        assert!((p95 - 931.0).abs() < 1e-6, "{p95}");
    }
}
