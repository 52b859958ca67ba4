//! A recorded scene drawn to PNG with plotters (`rowguard replay --png DIR`), so that a
//! picture of a frame exists without Foxglove.
//!
//! It draws what the file's `/rowguard/scene` channel holds for the frame, seen from
//! above: the junction's lines, each box (rotated by its pose), each label.

use super::Recording;
use foxglove::messages::{CubePrimitive, LinePrimitive, Pose, SceneEntity, line_primitive};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Why a picture could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PictureError {
    /// The recording holds no scene for the frame.
    #[error("the recording has no scene for frame {0}")]
    NoScene(u64),
    /// No font to write the labels with.
    #[error("{0}")]
    NoFont(String),
    /// Plotters failed.
    #[error("drawing frame {frame}: {message}")]
    Draw {
        /// The frame.
        frame: u64,
        /// What failed.
        message: String,
    },
}

/// Half the side of the square drawn, metres.
const HALF: f64 = 32.0;

fn heading(pose: Option<&Pose>) -> f64 {
    pose.and_then(|p| p.orientation)
        .map_or(0.0, |q| 2.0 * q.z.atan2(q.w))
}

fn colour(c: Option<&foxglove::messages::Color>) -> RGBAColor {
    let c = c.copied().unwrap_or_default();
    let byte = |v: f64| (v.clamp(0.0, 1.0) * 255.0) as u8;
    RGBAColor(byte(c.r), byte(c.g), byte(c.b), c.a.clamp(0.0, 1.0))
}

fn line_points(l: &LinePrimitive) -> Vec<(f64, f64)> {
    let mut points: Vec<(f64, f64)> = l.points.iter().map(|p| (p.x, p.y)).collect();
    if l.r#type == line_primitive::Type::LineLoop as i32
        && let Some(&first) = points.first()
    {
        points.push(first);
    }
    points
}

fn cube_corners(c: &CubePrimitive) -> Vec<(f64, f64)> {
    let at = c.pose.as_ref().and_then(|p| p.position).unwrap_or_default();
    let size = c.size.unwrap_or_default();
    let h = heading(c.pose.as_ref());
    let (cos, sin) = (h.cos(), h.sin());
    [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
        .iter()
        .map(|(a, b)| {
            let (dx, dy) = (a * size.x / 2.0, b * size.y / 2.0);
            (at.x + dx * cos - dy * sin, at.y + dx * sin + dy * cos)
        })
        .collect()
}

/// The entities of frame `index`'s scene with the junction (sent with an earlier update).
fn entities_of(recording: &Recording, index: u64) -> Result<Vec<&SceneEntity>, PictureError> {
    let (_, update) = recording
        .scenes
        .iter()
        .rev()
        .find(|(k, _)| *k == index)
        .ok_or(PictureError::NoScene(index))?;
    let mut entities: Vec<&SceneEntity> = recording
        .scenes
        .iter()
        .flat_map(|(_, u)| &u.entities)
        .filter(|e| e.id == "junction")
        .take(1)
        .collect();
    entities.extend(update.entities.iter().filter(|e| e.id != "junction"));
    Ok(entities)
}

/// Draws frame `index` of `recording` to `path`.
pub fn draw_frame(recording: &Recording, index: u64, path: &Path) -> Result<(), PictureError> {
    let entities = entities_of(recording, index)?;
    crate::fonts::register().map_err(PictureError::NoFont)?;
    let failed = |e: &dyn std::fmt::Display| PictureError::Draw {
        frame: index,
        message: e.to_string(),
    };
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| failed(&e))?;
    let header = recording.header();
    let caption = format!(
        "session {} ({}), frame {index}",
        &header.session_id[..header.session_id.len().min(8)],
        header.planner.title()
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(-HALF..HALF, -HALF..HALF)
        .map_err(|e| failed(&e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x east (m)")
        .y_desc("y north (m)")
        .draw()
        .map_err(|e| failed(&e))?;
    for e in &entities {
        for l in &e.lines {
            let style = colour(l.color.as_ref()).stroke_width((l.thickness * 8.0).max(1.0) as u32);
            chart
                .draw_series(std::iter::once(PathElement::new(line_points(l), style)))
                .map_err(|e| failed(&e))?;
        }
        for c in &e.cubes {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    cube_corners(c),
                    colour(c.color.as_ref()).filled(),
                )))
                .map_err(|e| failed(&e))?;
        }
    }
    for e in &entities {
        for t in &e.texts {
            let at = t.pose.as_ref().and_then(|p| p.position).unwrap_or_default();
            // The answer goes to the top left, wrapped; a label beside its box.
            let (rows, origin, size) = if e.id == "decision" {
                (wrapped(&t.text, 90), (-HALF + 1.0, HALF - 1.0), 16)
            } else {
                (
                    t.text.lines().map(str::to_string).collect(),
                    (at.x + 1.0, at.y + 1.2),
                    13,
                )
            };
            for (k, row) in rows.into_iter().enumerate() {
                let y = origin.1 - k as f64 * 1.4;
                chart
                    .draw_series(std::iter::once(Text::new(
                        row,
                        (origin.0, y),
                        ("sans-serif", size),
                    )))
                    .map_err(|e| failed(&e))?;
            }
        }
    }
    root.present().map_err(|e| failed(&e))
}

/// `text`'s lines, each broken at spaces into rows of at most `width` characters.
fn wrapped(text: &str, width: usize) -> Vec<String> {
    let mut rows = Vec::new();
    for line in text.lines() {
        let mut row = String::new();
        for word in line.split(' ') {
            if !row.is_empty() && row.len() + 1 + word.len() > width {
                rows.push(std::mem::take(&mut row));
            }
            if !row.is_empty() {
                row.push(' ');
            }
            row.push_str(word);
        }
        rows.push(row);
    }
    rows
}

/// Draws each of `frames` (every frame with a scene when empty) into `dir` as
/// `frame-<index>.png`, and returns the files written.
pub fn draw_frames(
    recording: &Recording,
    frames: &[u64],
    dir: &Path,
) -> Result<Vec<PathBuf>, PictureError> {
    let mut chosen: Vec<u64> = if frames.is_empty() {
        recording.scenes.iter().map(|(k, _)| *k).collect()
    } else {
        frames.to_vec()
    };
    chosen.dedup();
    let mut written = Vec::with_capacity(chosen.len());
    for index in chosen {
        let path = dir.join(format!("frame-{index:05}.png"));
        draw_frame(recording, index, &path)?;
        written.push(path);
    }
    Ok(written)
}
