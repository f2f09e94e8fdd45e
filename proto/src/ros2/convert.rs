//! ROS 2 sensor data into Fly0's own arrays: the XYZ of a `PointCloud2`
//! of any field layout, the RGB and the depth (mm) of an `Image`.
//!
//! Every size is checked against the message's own bytes before anything is
//! allocated, with overflow-checked arithmetic, so a hostile header cannot
//! make the edge allocate more than the payload it sent.

use super::msgs::{point_datatype, Image, PointCloud2, PointField};
use super::Ros2Error;

/// Most points accepted in one cloud (the Fly0 LiDAR message's own limit).
pub const MAX_POINTS: usize = crate::sensors::MAX_POINTS as usize;
/// Largest image side accepted (px).
pub const MAX_IMAGE_SIDE: u32 = crate::sensors::MAX_IMAGE_SIDE;

/// The XYZ returns of a cloud.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CloudPoints {
    /// Finite returns, in the cloud's frame (m).
    pub points: Vec<[f32; 3]>,
    /// Points with a NaN or infinite coordinate (no return), skipped.
    pub non_finite: usize,
}

#[derive(Clone, Copy)]
enum Scalar {
    F32,
    F64,
}

fn coordinate(
    fields: &[PointField<'_>],
    name: &'static str,
    point_step: usize,
) -> Result<(usize, Scalar), Ros2Error> {
    let field = fields
        .iter()
        .find(|f| f.name == name)
        .ok_or_else(|| Ros2Error::invalid("fields", format!("no `{name}` field")))?;
    let (scalar, size) = match field.datatype {
        point_datatype::FLOAT32 => (Scalar::F32, 4),
        point_datatype::FLOAT64 => (Scalar::F64, 8),
        other => {
            return Err(Ros2Error::invalid(
                "fields",
                format!("`{name}` has datatype {other}, not FLOAT32 (7) or FLOAT64 (8)"),
            ))
        }
    };
    if field.count != 1 {
        return Err(Ros2Error::invalid(
            "fields",
            format!("`{name}` has count {}", field.count),
        ));
    }
    let offset = field.offset as usize;
    if offset + size > point_step {
        return Err(Ros2Error::invalid(
            "fields",
            format!("`{name}` at offset {offset} overruns point_step {point_step}"),
        ));
    }
    Ok((offset, scalar))
}

fn read_scalar(point: &[u8], (offset, scalar): (usize, Scalar), big_endian: bool) -> f32 {
    // The layout check guarantees the bytes are there.
    match scalar {
        Scalar::F32 => {
            let mut b = [0u8; 4];
            b.copy_from_slice(&point[offset..offset + 4]);
            if big_endian {
                f32::from_be_bytes(b)
            } else {
                f32::from_le_bytes(b)
            }
        }
        Scalar::F64 => {
            let mut b = [0u8; 8];
            b.copy_from_slice(&point[offset..offset + 8]);
            (if big_endian {
                f64::from_be_bytes(b)
            } else {
                f64::from_le_bytes(b)
            }) as f32
        }
    }
}

fn product(a: u32, b: u32, field: &'static str) -> Result<usize, Ros2Error> {
    (a as usize)
        .checked_mul(b as usize)
        .ok_or_else(|| Ros2Error::invalid(field, format!("{a} × {b} overflows")))
}

impl PointCloud2<'_> {
    /// The cloud's finite XYZ points, row by row.
    pub fn xyz(&self) -> Result<CloudPoints, Ros2Error> {
        let point_step = self.point_step as usize;
        if point_step == 0 {
            return Err(Ros2Error::invalid("point_step", "0"));
        }
        let fields = [
            coordinate(&self.fields, "x", point_step)?,
            coordinate(&self.fields, "y", point_step)?,
            coordinate(&self.fields, "z", point_step)?,
        ];
        let count = product(self.width, self.height, "width × height")?;
        if count > MAX_POINTS {
            return Err(Ros2Error::invalid(
                "width × height",
                format!("{count} points > {MAX_POINTS}"),
            ));
        }
        let row_bytes = product(self.width, self.point_step, "width × point_step")?;
        if (self.row_step as usize) < row_bytes {
            return Err(Ros2Error::invalid(
                "row_step",
                format!("{} < width × point_step = {row_bytes}", self.row_step),
            ));
        }
        let expected = product(self.row_step, self.height, "row_step × height")?;
        if self.data.len() != expected {
            return Err(Ros2Error::invalid(
                "data",
                format!("{} bytes, row_step × height = {expected}", self.data.len()),
            ));
        }
        let mut out = CloudPoints {
            points: Vec::with_capacity(count),
            non_finite: 0,
        };
        let big = self.is_bigendian;
        let packed_le_f32 = !big
            && matches!(
                fields,
                [(0, Scalar::F32), (4, Scalar::F32), (8, Scalar::F32)]
            );
        for row in self.data.chunks_exact(self.row_step.max(1) as usize) {
            for point in row[..row_bytes].chunks_exact(point_step) {
                let p = if packed_le_f32 {
                    // The common layout (x y z first, little-endian f32).
                    let f = |i: usize| {
                        f32::from_le_bytes([point[i], point[i + 1], point[i + 2], point[i + 3]])
                    };
                    [f(0), f(4), f(8)]
                } else {
                    fields.map(|field| read_scalar(point, field, big))
                };
                if p.iter().all(|v| v.is_finite()) {
                    out.points.push(p);
                } else {
                    out.non_finite += 1;
                }
            }
        }
        Ok(out)
    }
}

/// Depth pixels that carry no measurement become this (as in the Fly0
/// camera message).
pub const NO_DEPTH_MM: u16 = 0;

impl Image<'_> {
    fn checked_rows(&self, bytes_per_px: u32) -> Result<(usize, usize), Ros2Error> {
        if self.width == 0
            || self.height == 0
            || self.width > MAX_IMAGE_SIDE
            || self.height > MAX_IMAGE_SIDE
        {
            return Err(Ros2Error::invalid(
                "width × height",
                format!(
                    "{} × {} (each side 1–{MAX_IMAGE_SIDE})",
                    self.width, self.height
                ),
            ));
        }
        let row_bytes = product(self.width, bytes_per_px, "width × bytes per pixel")?;
        let step = self.step as usize;
        if step < row_bytes {
            return Err(Ros2Error::invalid(
                "step",
                format!("{step} < {row_bytes} bytes a row"),
            ));
        }
        let expected = product(self.step, self.height, "step × height")?;
        if self.data.len() != expected {
            return Err(Ros2Error::invalid(
                "data",
                format!("{} bytes, step × height = {expected}", self.data.len()),
            ));
        }
        Ok((row_bytes, step))
    }

    fn rows(&self, row_bytes: usize, step: usize) -> impl Iterator<Item = &[u8]> {
        self.data
            .chunks_exact(step)
            .map(move |row| &row[..row_bytes])
    }

    /// The image as sRGB triplets, row-major (`rgb8`, `bgr8`, `mono8`).
    pub fn rgb(&self) -> Result<Vec<u8>, Ros2Error> {
        let bytes_per_px = match self.encoding {
            "rgb8" | "bgr8" => 3,
            "mono8" => 1,
            other => return Err(Ros2Error::Encoding(other.to_owned())),
        };
        let (row_bytes, step) = self.checked_rows(bytes_per_px)?;
        let pixels = self.width as usize * self.height as usize;
        let mut out = Vec::with_capacity(pixels * 3);
        match self.encoding {
            "rgb8" if step == row_bytes => out.extend_from_slice(self.data),
            "rgb8" => self
                .rows(row_bytes, step)
                .for_each(|row| out.extend_from_slice(row)),
            "bgr8" => {
                for row in self.rows(row_bytes, step) {
                    for px in row.chunks_exact(3) {
                        out.extend_from_slice(&[px[2], px[1], px[0]]);
                    }
                }
            }
            _ => {
                for row in self.rows(row_bytes, step) {
                    for &v in row {
                        out.extend_from_slice(&[v, v, v]);
                    }
                }
            }
        }
        Ok(out)
    }

    /// The image as depth in millimetres, 0 where there is no measurement:
    /// `16UC1` is millimetres already; `32FC1` is metres, and NaN, ±∞, ≤ 0
    /// or beyond 65.535 m become 0.
    pub fn depth_mm(&self) -> Result<Vec<u16>, Ros2Error> {
        let big = match self.is_bigendian {
            0 => false,
            1 => true,
            other => return Err(Ros2Error::invalid("is_bigendian", other.to_string())),
        };
        let pixels = self.width as usize * self.height as usize;
        match self.encoding {
            "16UC1" | "mono16" => {
                let (row_bytes, step) = self.checked_rows(2)?;
                let mut out = Vec::with_capacity(pixels);
                for row in self.rows(row_bytes, step) {
                    out.extend(row.chunks_exact(2).map(|b| {
                        let b = [b[0], b[1]];
                        if big {
                            u16::from_be_bytes(b)
                        } else {
                            u16::from_le_bytes(b)
                        }
                    }));
                }
                Ok(out)
            }
            "32FC1" => {
                let (row_bytes, step) = self.checked_rows(4)?;
                let mut out = Vec::with_capacity(pixels);
                for row in self.rows(row_bytes, step) {
                    out.extend(row.chunks_exact(4).map(|b| {
                        let b = [b[0], b[1], b[2], b[3]];
                        let m = if big {
                            f32::from_be_bytes(b)
                        } else {
                            f32::from_le_bytes(b)
                        };
                        let mm = (m * 1000.0).round();
                        if mm.is_finite() && mm >= 1.0 && mm <= f32::from(u16::MAX) {
                            mm as u16
                        } else {
                            NO_DEPTH_MM
                        }
                    }));
                }
                Ok(out)
            }
            other => Err(Ros2Error::Encoding(other.to_owned())),
        }
    }
}
