//! What a profile would measure with other error settings: runs the
//! calibration (`fly0_sim::mllm::calibrate::calibrate`, the frames of
//! `fly0-sim calibrate`) once per point-noise σ, with a wrong-instance draw
//! rate (a fraction, or `own` for the profile's), and prints one line per
//! σ. Not a test: the tool behind the profiles' `point_sigma_px` and
//! wrong-instance settings. Run it in release.
//!
//! ```sh
//! cargo run --release -p fly0-sim --example calibrate_sweep -- PROFILE FRAMES SEED WRONG_DRAWS SIGMA...
//! ```

use fly0_sim::mllm::calibrate::{calibrate, CalibrateOptions};
use fly0_sim::mllm::Profile;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: calibrate_sweep PROFILE FRAMES SEED WRONG_DRAWS SIGMA...";
    let [name, frames, seed, draws, sigmas @ ..] = args.as_slice() else {
        return Err(usage.into());
    };
    let base = Profile::by_name(name).ok_or(format!("unknown profile {name}"))?;
    let options = CalibrateOptions {
        frames: frames.parse()?,
        seed: seed.parse()?,
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        ..CalibrateOptions::default()
    };
    let draws: f64 = match draws.as_str() {
        "own" => base.wrong_instance_rate,
        rate => rate.parse()?,
    };
    println!(
        "{name}: {} frames, seed {}, wrong-instance draws {:.1} %",
        options.frames,
        options.seed,
        100.0 * draws
    );
    println!("sigma_px  acc@20px  mean_err_px  wrong_instance  invalid");
    for sigma in sigmas {
        let mut profile = base;
        profile.point_sigma_px = sigma.parse()?;
        profile.wrong_instance_rate = draws;
        let r = calibrate(profile, options)?;
        println!(
            "{sigma:>8}  {:>7.1}%  {:>11.1}  {:>13.1}%  {:>6.1}%",
            100.0 * r.point_acc_20px,
            r.mean_pixel_error_px,
            100.0 * r.wrong_instance_rate,
            100.0 * r.invalid_rate
        );
    }
    Ok(())
}
