//! Times `OccupancyMap::insert_scan` on a scan file written by `write_scan`
//! and prints median / P95, for the OctoMap side-by-side in `bench/octomap`.
//!
//! Two cases, each over RUNS inserts of the same scan:
//! * `fresh`: into an empty map (every endpoint voxel turns occupied and is
//!   inflated; the worst case, and what OctoMap's fresh-tree case does);
//! * `steady`: into a map that already holds the scan (the 10 Hz steady state).
//!
//! Usage: `cargo run --release -p fly0-edge --example insert_scan_timing -- SCAN.bin [RUNS] [THREADS]`
//! (`THREADS` sets `OccupancyConfig::trace_threads`, default 1).

use std::process::ExitCode;
use std::time::Instant;

use fly0_edge::occupancy::synthetic::ScanFile;
use fly0_edge::occupancy::{OccupancyConfig, OccupancyMap, ScanReport};

struct Stats {
    median_ms: f64,
    p95_ms: f64,
    min_ms: f64,
    mean_ms: f64,
}

fn stats(mut ms: Vec<f64>) -> Stats {
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| ms[((ms.len() - 1) as f64 * q).round() as usize];
    Stats {
        median_ms: at(0.5),
        p95_ms: at(0.95),
        min_ms: ms[0],
        mean_ms: ms.iter().sum::<f64>() / ms.len() as f64,
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: insert_scan_timing SCAN.bin [RUNS] [THREADS]")?;
    let runs: usize = args.next().map_or(Ok(50), |s| s.parse())?;
    let threads: usize = args.next().map_or(Ok(1), |s| s.parse())?;
    if runs == 0 {
        return Err("RUNS must be at least 1".into());
    }
    let file = ScanFile::from_bytes(&std::fs::read(&path)?)?;
    let config = OccupancyConfig {
        voxel_size_m: file.voxel_size_m,
        max_range_m: file.max_range_m,
        trace_threads: threads,
        ..OccupancyConfig::default()
    };
    let mut map = OccupancyMap::new(config)?;
    let pose = file.scan.world_from_lidar;
    let points = &file.scan.points_in_lidar;
    map.recenter(pose.translation())?;
    if map.window_bounds_m() != file.window_m {
        return Err("the map's window differs from the one stored in the scan file".into());
    }
    let mut stamp = 0i64;
    let mut report = ScanReport::default();

    let mut fresh = Vec::with_capacity(runs);
    for _ in 0..runs {
        map.clear();
        stamp += 100_000_000;
        let t = Instant::now();
        report = map.insert_scan(points, &pose, stamp)?;
        fresh.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let first = report;
    for _ in 0..5 {
        stamp += 100_000_000;
        map.insert_scan(points, &pose, stamp)?;
    }
    let mut steady = Vec::with_capacity(runs);
    for _ in 0..runs {
        stamp += 100_000_000;
        let t = Instant::now();
        report = map.insert_scan(points, &pose, stamp)?;
        steady.push(t.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "scan: {path}, {} points, {runs} runs per case, trace_threads {threads}, hot loops {}",
        points.len(),
        fly0_edge::occupancy::hot_loop_instruction_set()
    );
    println!("fresh-map report:  {first:?}");
    println!("steady report:     {report:?}");
    println!("occupied voxels: {}", map.occupied_count());
    let (f, s) = (stats(fresh), stats(steady));
    for (name, st) in [("fresh", &f), ("steady", &s)] {
        println!(
            "rust {name:>6}: median {:.3} ms  p95 {:.3} ms  min {:.3} ms  mean {:.3} ms",
            st.median_ms, st.p95_ms, st.min_ms, st.mean_ms
        );
    }
    println!(
        "RESULT threads={threads} rust_fresh_median_ms={:.4} rust_fresh_p95_ms={:.4} rust_steady_median_ms={:.4} rust_steady_p95_ms={:.4}",
        f.median_ms, f.p95_ms, s.median_ms, s.p95_ms
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("insert_scan_timing: {e}");
            ExitCode::FAILURE
        }
    }
}
