//! Lidar points in and out of the packed layout a [`LidarBatch`] carries (as
//! sensor_msgs/PointCloud2 does): `point_count` records of `point_step` bytes, each field a
//! little-endian f32 at its declared offset.

use super::{LidarBatch, PointField, PointFieldType};

/// One lidar return in the vehicle frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LidarPoint {
    /// Forward, metres.
    pub x: f32,
    /// Left, metres.
    pub y: f32,
    /// Up, metres.
    pub z: f32,
    /// Return intensity in [0, 1] (0 where the layout has none).
    pub intensity: f32,
}

/// Points a batch held that could not be used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Non-finite coordinates (organised clouds mark missing returns with NaN).
    pub not_finite: usize,
    /// Coordinates beyond the decoder's range bound.
    pub out_of_range: usize,
}

fn f32_at(record: &[u8], offset: usize) -> f32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&record[offset..offset + 4]);
    f32::from_le_bytes(b)
}

/// Decodes a validated batch into `out`, skipping non-finite points and points farther
/// than `max_range` metres (both counted, neither an error).
pub fn decode_into(batch: &LidarBatch, max_range: f32, out: &mut Vec<LidarPoint>) -> DecodeStats {
    let offset = |name: &str| {
        batch
            .fields
            .iter()
            .find(|f| f.name == name)
            .map(|f| f.offset as usize)
    };
    let (Some(ox), Some(oy), Some(oz)) = (offset("x"), offset("y"), offset("z")) else {
        return DecodeStats::default();
    };
    let oi = offset("intensity").filter(|o| o + 4 <= batch.point_step as usize);
    let mut stats = DecodeStats::default();
    let step = batch.point_step as usize;
    out.reserve(batch.point_count as usize);
    for record in batch.data.chunks_exact(step) {
        let (x, y, z) = (f32_at(record, ox), f32_at(record, oy), f32_at(record, oz));
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            stats.not_finite += 1;
            continue;
        }
        if x.abs() > max_range || y.abs() > max_range || z.abs() > max_range {
            stats.out_of_range += 1;
            continue;
        }
        let intensity = oi.map_or(0.0, |o| f32_at(record, o));
        out.push(LidarPoint {
            x,
            y,
            z,
            intensity: if intensity.is_finite() {
                intensity
            } else {
                0.0
            },
        });
    }
    stats
}

/// Packs `points` as a batch with fields x, y, z and intensity (16 bytes a point).
pub fn encode(sensor_id: &str, points: &[LidarPoint]) -> LidarBatch {
    let mut data = Vec::with_capacity(points.len() * 16);
    for p in points {
        for v in [p.x, p.y, p.z, p.intensity] {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    LidarBatch {
        sensor_id: sensor_id.into(),
        fields: ["x", "y", "z", "intensity"]
            .iter()
            .enumerate()
            .map(|(k, name)| PointField {
                name: name.to_string(),
                offset: 4 * k as u32,
                datatype: PointFieldType::Float32,
            })
            .collect(),
        point_step: 16,
        point_count: points.len() as u32,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_round_trip_and_bad_ones_are_counted() {
        let mut points: Vec<LidarPoint> = (0..50)
            .map(|i| LidarPoint {
                x: i as f32 * 0.5,
                y: -(i as f32),
                z: 0.25,
                intensity: 0.5,
            })
            .collect();
        let batch = encode("roof", &points);
        assert_eq!(batch.data.len(), 800);
        let mut out = Vec::new();
        assert_eq!(
            decode_into(&batch, 1000.0, &mut out),
            DecodeStats::default()
        );
        assert_eq!(out, points);
        points[3].x = f32::NAN;
        points[7].y = 1e9;
        let mut out = Vec::new();
        let stats = decode_into(&encode("roof", &points), 1000.0, &mut out);
        assert_eq!(
            (stats.not_finite, stats.out_of_range, out.len()),
            (1, 1, 48)
        );
    }

    #[test]
    fn a_layout_with_padding_and_reordered_fields_decodes() {
        // z, pad, x, y at offsets 0, 4, 8, 12 of a 20-byte record.
        let mut data = Vec::new();
        for (x, y, z) in [(1.0f32, 2.0f32, 3.0f32), (4.0, 5.0, 6.0)] {
            for v in [z, 0.0, x, y, 9.0] {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let field = |name: &str, offset| PointField {
            name: name.into(),
            offset,
            datatype: PointFieldType::Float32,
        };
        let batch = LidarBatch {
            sensor_id: String::new(),
            fields: vec![field("z", 0), field("x", 8), field("y", 12)],
            point_step: 20,
            point_count: 2,
            data,
        };
        let mut out = Vec::new();
        decode_into(&batch, 100.0, &mut out);
        assert_eq!(
            (out[1].x, out[1].y, out[1].z, out[1].intensity),
            (4.0, 5.0, 6.0, 0.0)
        );
    }
}
