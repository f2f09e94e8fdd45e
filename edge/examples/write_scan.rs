//! Writes a synthetic benchmark scan of the fixed scene to a file, for the
//! OctoMap side-by-side in `bench/octomap` (layout:
//! `fly0_edge::occupancy::synthetic::ScanFile`).
//!
//! Usage:
//! * `write_scan OUT.bin livox [POINTS] [SEED]`: a Livox-Mid-360-like scan
//!   (default 20 000 points, seed 1);
//! * `write_scan OUT.bin spinning [RINGS] [COLUMNS] [SEED]`: a spinning
//!   LiDAR's organised scan over ±16.6° (default 64 × 1024, an Ouster
//!   OS1-64; seed 1).

use std::process::ExitCode;

use fly0_edge::occupancy::synthetic::{livox_like_scan, spinning_scan, ScanFile};
use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap};

/// Half the vertical field of view of the spinning pattern, degrees.
const SPINNING_HALF_FOV_DEG: f64 = 16.6;

const USAGE: &str =
    "usage: write_scan OUT.bin livox [POINTS] [SEED] | write_scan OUT.bin spinning [RINGS] [COLUMNS] [SEED]";

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args.next().ok_or(USAGE)?;
    let pattern = args.next().ok_or(USAGE)?;
    let mut number = |default: u64| -> Result<u64, Box<dyn std::error::Error>> {
        Ok(args.next().map_or(Ok(default), |s| s.parse())?)
    };
    let scan = match pattern.as_str() {
        "livox" => {
            let n = number(20_000)? as usize;
            livox_like_scan(n, number(1)?)?
        }
        "spinning" => {
            let rings = number(64)? as usize;
            let columns = number(1024)? as usize;
            spinning_scan(rings, columns, SPINNING_HALF_FOV_DEG, number(1)?)?
        }
        other => return Err(format!("unknown pattern {other:?}; {USAGE}").into()),
    };
    let config = OccupancyConfig::default();
    let mut map = OccupancyMap::new(config.clone())?;
    map.recenter(scan.world_from_lidar.translation())?;
    let ranges: Vec<f32> = scan.points_in_lidar.iter().map(|p| p.norm()).collect();
    let returns = ranges.iter().filter(|&&r| r > 0.0).count();
    let mean = ranges.iter().sum::<f32>() / returns.max(1) as f32;
    let beyond = ranges
        .iter()
        .filter(|&&r| r as f64 > config.max_range_m)
        .count();
    let file = ScanFile {
        scan,
        window_m: map.window_bounds_m(),
        max_range_m: config.max_range_m,
        voxel_size_m: config.voxel_size_m,
    };
    std::fs::write(&out, file.to_bytes())?;
    println!(
        "wrote {out}: {} points ({returns} returns), mean range {mean:.1} m, {beyond} beyond {} m, window {:?}",
        ranges.len(),
        config.max_range_m,
        (file.window_m.0.as_slice(), file.window_m.1.as_slice())
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("write_scan: {e}");
            ExitCode::FAILURE
        }
    }
}
