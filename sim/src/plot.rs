//! A top-down picture of a flight: obstacles (class colours), the true
//! path, the anchor history, the ground-truth goals and the start, drawn
//! with `plotters` into a buffer and written with the PNG writer the
//! camera uses.
//!
//! Legend (no text, so that no font is needed): grey grid every 5 m; the
//! path in blue; anchors as orange dots (lighter = older); ground-truth
//! endpoints as green crosses inside a 5 m success circle; the start as a
//! black square.

use fly0_edge::geometry::FloatComponentwise;
use std::path::Path;

use nalgebra::{Vector2, Vector3};
use plotters::prelude::*;
use thiserror::Error;

use crate::camera::{write_rgb_png, ImageError};
use crate::geometry::rotate_z;
use crate::scene::Scene;

/// Why the picture could not be made.
#[derive(Debug, Error)]
pub enum PlotError {
    /// Drawing failed.
    #[error("drawing: {0}")]
    Draw(String),
    /// Writing the PNG failed.
    #[error(transparent)]
    Png(#[from] ImageError),
}

/// What to draw.
#[derive(Debug, Clone, Default)]
pub struct TopDown<'a> {
    /// The world (footprints).
    pub scene: Option<&'a Scene>,
    /// True path (ENU, m).
    pub path: Vec<Vector3<f64>>,
    /// Anchor positions in the order they were held (true frame).
    pub anchors: Vec<Vector3<f64>>,
    /// Ground-truth endpoints.
    pub goals: Vec<Vector3<f64>>,
    /// Success radius around each goal (m).
    pub success_radius_m: f64,
    /// Take-off point.
    pub start: Vector3<f64>,
}

/// Side of the picture (px).
const SIDE: u32 = 800;
/// Margin around what is drawn (m).
const MARGIN_M: f64 = 8.0;

impl<'a> TopDown<'a> {
    /// The picture of `episode` flown along `record` in `scene`: the true
    /// path, the anchors as recorded, the clause endpoints and the start.
    pub fn of_flight(
        scene: &'a Scene,
        episode: &crate::episode::Episode,
        record: &crate::metrics::FlightRecord,
    ) -> Self {
        TopDown {
            scene: Some(scene),
            path: record
                .samples
                .iter()
                .map(|s| Vector3::from(s.position_m))
                .collect(),
            anchors: record
                .anchors
                .iter()
                .filter_map(|a| a.anchor_m.map(Vector3::from))
                .collect(),
            goals: episode
                .clauses
                .iter()
                .map(|c| Vector3::from(c.endpoint_m))
                .collect(),
            success_radius_m: episode.success_radius_m,
            start: Vector3::from(episode.start.position_m),
        }
    }

    /// The square region to show: the path, anchors, goals and start with a
    /// margin (the scene may be much larger than the flight).
    fn bounds(&self) -> (Vector2<f64>, Vector2<f64>) {
        let points = self
            .path
            .iter()
            .chain(&self.anchors)
            .chain(&self.goals)
            .chain(std::iter::once(&self.start))
            .map(|p| p.xy());
        let (mut lo, mut hi) = (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        );
        for p in points.filter(|p| p.is_finite()) {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        if !lo.is_finite() {
            lo = Vector2::repeat(-10.0);
            hi = Vector2::repeat(10.0);
        }
        let center = (lo + hi) / 2.0;
        let half = ((hi - lo).max() / 2.0 + MARGIN_M).max(10.0);
        (center.add_scalar(-half), center.add_scalar(half))
    }

    /// Draws into an RGB buffer of `SIDE × SIDE`.
    pub fn render(&self) -> Result<Vec<u8>, PlotError> {
        let mut rgb = vec![255u8; (SIDE * SIDE * 3) as usize];
        self.draw(&mut rgb)
            .map_err(|e| PlotError::Draw(e.to_string()))?;
        Ok(rgb)
    }

    /// Draws and writes a PNG.
    pub fn write_png(&self, path: &Path) -> Result<(), PlotError> {
        let rgb = self.render()?;
        write_rgb_png(path, SIDE, SIDE, &rgb)?;
        Ok(())
    }

    fn draw(&self, rgb: &mut [u8]) -> Result<(), Box<dyn std::error::Error + '_>> {
        let (lo, hi) = self.bounds();
        let root = BitMapBackend::with_buffer(rgb, (SIDE, SIDE)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root).build_cartesian_2d(lo.x..hi.x, lo.y..hi.y)?;
        let grid = RGBColor(225, 225, 225);
        let first = (lo / 5.0).ceil() * 5.0;
        let mut x = first.x;
        while x <= hi.x {
            chart.draw_series(LineSeries::new([(x, lo.y), (x, hi.y)], grid))?;
            x += 5.0;
        }
        let mut y = first.y;
        while y <= hi.y {
            chart.draw_series(LineSeries::new([(lo.x, y), (hi.x, y)], grid))?;
            y += 5.0;
        }
        if let Some(scene) = self.scene {
            chart.draw_series(scene.objects.iter().map(|o| {
                let c = o.color;
                Polygon::new(footprint(o), RGBColor(c[0], c[1], c[2]).filled())
            }))?;
        }
        for goal in &self.goals {
            let ring: Vec<(f64, f64)> = (0..=64)
                .map(|i| {
                    let a = f64::from(i) / 64.0 * std::f64::consts::TAU;
                    let r = self.success_radius_m;
                    (goal.x + r * a.cos(), goal.y + r * a.sin())
                })
                .collect();
            chart.draw_series(LineSeries::new(ring, RGBColor(60, 170, 80)))?;
        }
        let n = self.anchors.len().max(1) as f64;
        chart.draw_series(self.anchors.iter().enumerate().map(|(i, a)| {
            let fade = 1.0 - (i as f64 + 1.0) / n;
            let g = (140.0 + 90.0 * fade) as u8;
            Circle::new((a.x, a.y), 4, RGBColor(240, g, 40).filled())
        }))?;
        chart.draw_series(LineSeries::new(
            self.path.iter().map(|p| (p.x, p.y)),
            BLUE.stroke_width(2),
        ))?;
        chart.draw_series(
            self.goals
                .iter()
                .map(|g| Cross::new((g.x, g.y), 7, RGBColor(30, 140, 50).stroke_width(3))),
        )?;
        let s = self.start;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(s.x - 0.6, s.y - 0.6), (s.x + 0.6, s.y + 0.6)],
            BLACK.filled(),
        )))?;
        root.present()?;
        Ok(())
    }
}

/// The object's footprint rectangle (world xy).
fn footprint(o: &crate::scene::SceneObject) -> Vec<(f64, f64)> {
    let [sx, sy, _] = o.size_m;
    let yaw = o.yaw_deg.to_radians();
    let center = Vector3::from(o.position_m);
    [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
        .iter()
        .map(|&(a, b)| {
            let local = Vector3::new(a * sx / 2.0, b * sy / 2.0, 0.0);
            let p = center + rotate_z(local, yaw);
            (p.x, p.y)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Class, SceneKind, SceneObject};

    fn pixel(rgb: &[u8], x: u32, y: u32) -> [u8; 3] {
        let i = ((y * SIDE + x) * 3) as usize;
        [rgb[i], rgb[i + 1], rgb[i + 2]]
    }

    /// A car drawn where it stands: the view is centred on the path, so a
    /// world point maps to a known pixel.
    #[test]
    fn obstacles_and_the_path_land_where_they_are() {
        let mut car = SceneObject::new(Class::Car, [0.0, 0.0, 0.0], 0.0, [4.0, 2.0, 1.5]);
        car.color = [200, 30, 35];
        let scene = Scene {
            name: "t".into(),
            kind: SceneKind::Custom,
            seed: None,
            extent_m: [50.0, 50.0],
            objects: vec![car],
        };
        let plot = TopDown {
            scene: Some(&scene),
            path: vec![
                Vector3::new(-10.0, -10.0, 2.0),
                Vector3::new(10.0, 10.0, 2.0),
            ],
            anchors: vec![],
            goals: vec![],
            success_radius_m: 5.0,
            start: Vector3::new(-10.0, -10.0, 0.0),
        };
        let rgb = plot.render().unwrap();
        // Bounds: centre (0, 0), half-side 10 + 8 = 18 m → 800 px / 36 m.
        let to_px = |x: f64, y: f64| {
            let s = f64::from(SIDE) / 36.0;
            (((x + 18.0) * s) as u32, ((18.0 - y) * s) as u32)
        };
        let (cx, cy) = to_px(1.5, 0.5);
        assert_eq!(pixel(&rgb, cx, cy), [200, 30, 35], "inside the car");
        let (ex, ey) = to_px(2.5, 6.5);
        assert_eq!(pixel(&rgb, ex, ey), [255, 255, 255], "empty ground");
        let (px, py) = to_px(5.0, 5.0);
        let p = pixel(&rgb, px, py);
        assert!(p[2] > 200 && p[0] < 80, "the path is blue there: {p:?}");
    }
}
