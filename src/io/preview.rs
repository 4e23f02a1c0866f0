//! Depth previews: the map colour-mapped, and below it a colour bar with its scale in
//! metres, so that a reader can tell distances from colours.

use std::path::Path;

use super::{DepthMap, write_image};
use crate::error::Result;

/// The strip under the map, in glyph pixels (times the preview's scale): a gap, the
/// bar, a gap, the labels and a gap.
const GAP: u32 = 2;
const BAR: u32 = 4;
const STRIP: u32 = GAP + BAR + GAP + GLYPH_H + GAP;

/// The labels' glyphs: 3 x 5 pixels, a column of space after each.
const GLYPH_W: u32 = 3;
const GLYPH_H: u32 = 5;

/// A glyph's rows, the top first, each three bits left to right.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [0b111, 0b101, 0b101, 0b101, 0b111],
        '1' => [0b010, 0b110, 0b010, 0b010, 0b111],
        '2' => [0b111, 0b001, 0b111, 0b100, 0b111],
        '3' => [0b111, 0b001, 0b111, 0b001, 0b111],
        '4' => [0b101, 0b101, 0b111, 0b001, 0b001],
        '5' => [0b111, 0b100, 0b111, 0b001, 0b111],
        '6' => [0b111, 0b100, 0b111, 0b101, 0b111],
        '7' => [0b111, 0b001, 0b001, 0b001, 0b001],
        '8' => [0b111, 0b101, 0b111, 0b101, 0b111],
        '9' => [0b111, 0b101, 0b111, 0b001, 0b111],
        '.' => [0b000, 0b000, 0b000, 0b000, 0b010],
        '-' => [0b000, 0b000, 0b111, 0b000, 0b000],
        'm' => [0b000, 0b000, 0b110, 0b111, 0b101],
        _ => [0; 5],
    }
}

const BACKGROUND: image::Rgb<u8> = image::Rgb([24, 24, 24]);
const INK: image::Rgb<u8> = image::Rgb([255, 255, 255]);

/// A depth as its label: one decimal below 10 m, none above.
fn label(metres: f32) -> String {
    if metres.abs() < 10.0 {
        format!("{metres:.1} m")
    } else {
        format!("{metres:.0} m")
    }
}

/// Draws `text` with its left edge at `x` and its top at `y`, each glyph pixel
/// `scale` pixels wide; what falls outside the image is left out.
fn draw_text(img: &mut image::RgbImage, text: &str, x: i64, y: u32, scale: u32) {
    for (k, c) in text.chars().enumerate() {
        let left = x + (k as u32 * (GLYPH_W + 1) * scale) as i64;
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..GLYPH_W {
                if bits >> (GLYPH_W - 1 - col) & 1 == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = left + ((col * scale + dx) as i64);
                        let py = y + row as u32 * scale + dy;
                        if (0..img.width() as i64).contains(&px) && py < img.height() {
                            img.put_pixel(px as u32, py, INK);
                        }
                    }
                }
            }
        }
    }
}

/// How wide `text` is drawn at `scale`.
fn text_width(text: &str, scale: u32) -> i64 {
    (text.chars().count() as u32 * (GLYPH_W + 1) * scale) as i64 - scale as i64
}

impl DepthMap {
    /// A colour-mapped 8-bit preview (near = warm, far = cool), scaled to the 2nd-98th
    /// percentile of the finite depths, with a colour bar under the map labelled in
    /// metres at its ends and middle.
    pub fn write_preview(&self, path: &Path) -> Result<()> {
        let mut finite: Vec<f32> = self
            .metres
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .collect();
        finite.sort_by(f32::total_cmp);
        let pick = |q: f32| {
            finite
                .get(((finite.len() as f32 - 1.0) * q) as usize)
                .copied()
                .unwrap_or(0.0)
        };
        let (lo, hi) = (pick(0.02), pick(0.98).max(pick(0.02) + 1e-6));
        let (width, height) = (self.width as u32, self.height as u32);
        // Glyph pixels grow with the map: 1 up to 512 wide, 2 up to 1024, ...
        let scale = width.div_ceil(512).max(1);
        let mut img = image::RgbImage::from_pixel(width, height + STRIP * scale, BACKGROUND);
        for (i, &d) in self.metres.iter().enumerate() {
            let t = if d.is_finite() {
                ((d - lo) / (hi - lo)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let (x, y) = ((i % self.width) as u32, (i / self.width) as u32);
            img.put_pixel(x, y, image::Rgb(colormap(t)));
        }
        let margin = (8 * scale).min(width / 8);
        let bar = margin..width.saturating_sub(margin).max(margin + 1);
        let span = (bar.end - bar.start - 1).max(1) as f32;
        let top = height + GAP * scale;
        for x in bar.clone() {
            let colour = image::Rgb(colormap((x - bar.start) as f32 / span));
            for y in top..top + BAR * scale {
                img.put_pixel(x, y, colour);
            }
        }
        let text_top = top + (BAR + GAP) * scale;
        let mid = (lo + hi) / 2.0;
        let (first, middle, last) = (label(lo), label(mid), label(hi));
        draw_text(&mut img, &first, bar.start as i64, text_top, scale);
        let centre = (bar.start + bar.end) as i64 / 2;
        draw_text(
            &mut img,
            &middle,
            centre - text_width(&middle, scale) / 2,
            text_top,
            scale,
        );
        draw_text(
            &mut img,
            &last,
            bar.end as i64 - text_width(&last, scale),
            text_top,
            scale,
        );
        write_image(path, &img)
    }
}

/// A perceptually ordered blue-to-red ramp (piecewise linear through five colours).
fn colormap(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.19, 0.07, 0.23],
        [0.16, 0.47, 0.93],
        [0.24, 0.87, 0.46],
        [0.98, 0.73, 0.21],
        [0.48, 0.02, 0.01],
    ];
    // Near (t = 0) is warm: run the ramp backwards.
    let s = (1.0 - t) * (STOPS.len() - 1) as f32;
    let i = (s as usize).min(STOPS.len() - 2);
    let f = s - i as f32;
    let c = |k: usize| ((STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f) * 255.0).round() as u8;
    [c(0), c(1), c(2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The map keeps its colours above a strip holding the whole ramp, near to far
    /// from left to right, and the labels of the scale's ends and middle.
    #[test]
    fn previews_carry_a_colour_bar_with_their_scale() {
        let (w, h) = (512usize, 256usize);
        // Depth rising along the width from 1 m to 5 m.
        let map = DepthMap {
            width: w,
            height: h,
            metres: (0..w * h)
                .map(|i| 1.0 + 4.0 * (i % w) as f32 / (w - 1) as f32)
                .collect(),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("preview.png");
        map.write_preview(&path).unwrap();
        let img = image::open(&path).unwrap().into_rgb8();
        assert_eq!((img.width(), img.height()), (w as u32, h as u32 + STRIP));
        // The map's nearest column is warm, its farthest cool, as the ramp's ends.
        assert_eq!(img.get_pixel(0, 0).0, colormap(0.0));
        assert_eq!(img.get_pixel(w as u32 - 1, 0).0, colormap(1.0));
        let bar_row = h as u32 + GAP + 1;
        assert_eq!(img.get_pixel(8, bar_row).0, colormap(0.0));
        assert_eq!(img.get_pixel(w as u32 - 9, bar_row).0, colormap(1.0));
        // The labels are drawn: 2nd and 98th percentiles and their mean.
        let (lo, hi) = (1.0 + 4.0 * 10.0 / 511.0, 1.0 + 4.0 * 501.0 / 511.0);
        assert_eq!((label(lo), label(hi)), ("1.1 m".into(), "4.9 m".into()));
        let ink = |x0: u32, x1: u32| {
            (x0..x1)
                .flat_map(|x| {
                    (h as u32 + STRIP - GAP - GLYPH_H..h as u32 + STRIP - GAP).map(move |y| (x, y))
                })
                .filter(|&(x, y)| img.get_pixel(x, y) == &INK)
                .count()
        };
        let first = ink(8, 8 + text_width("1.1 m", 1) as u32);
        assert!(first > 20, "{first} ink pixels in the first label");
        assert!(ink(200, 312) > 20, "the middle label");
        assert!(ink(w as u32 - 8 - text_width("4.9 m", 1) as u32, w as u32 - 8) > 20);
    }

    #[test]
    fn labels_are_metres_with_a_decimal_below_ten() {
        assert_eq!(label(2.345), "2.3 m");
        assert_eq!(label(12.6), "13 m");
        for c in "0123456789.m-".chars() {
            assert_ne!(glyph(c), [0; 5], "{c} has a glyph");
        }
    }
}
