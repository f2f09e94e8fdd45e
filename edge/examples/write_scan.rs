//! Writes the synthetic Livox-Mid-360-like benchmark scan to a file, for the
//! OctoMap side-by-side in `bench/octomap` (layout: `fly0_edge::occupancy::synthetic::ScanFile`).
//!
//! Usage: `cargo run --release -p fly0-edge --example write_scan -- OUT.bin [POINTS] [SEED]`

use std::process::ExitCode;

use fly0_edge::occupancy::synthetic::{livox_like_scan, ScanFile};
use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap};

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = args
        .next()
        .ok_or("usage: write_scan OUT.bin [POINTS] [SEED]")?;
    let n: usize = args.next().map_or(Ok(20_000), |s| s.parse())?;
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    let scan = livox_like_scan(n, seed)?;
    let config = OccupancyConfig::default();
    let mut map = OccupancyMap::new(config.clone())?;
    map.recenter(scan.world_from_lidar.translation())?;
    let ranges: Vec<f32> = scan.points_in_lidar.iter().map(|p| p.norm()).collect();
    let mean = ranges.iter().sum::<f32>() / ranges.len().max(1) as f32;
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
        "wrote {out}: {} points, mean range {mean:.1} m, {beyond} beyond {} m, window {:?}",
        ranges.len(),
        config.max_range_m,
        file.window_m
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
