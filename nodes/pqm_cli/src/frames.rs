//! Rendered frames to files: an animated GIF of an episode, a contact
//! sheet of captioned tiles (PNG), and a single frame as PNG.

use anyhow::{anyhow, bail, Context, Result};
use plotters::prelude::*;
use std::path::Path;

/// Tiles per contact-sheet row (fewer when there are fewer tiles).
pub const SHEET_COLUMNS: u32 = 6;
/// Pixels between tiles and around the sheet.
pub const SHEET_PAD: u32 = 6;
/// Height of the caption band above each tile.
pub const CAPTION_HEIGHT: u32 = 18;
/// A Fetch control step lasts 0.04 s: 4 hundredths, GIF's time unit.
const STEP_CENTISECONDS: usize = 4;
/// NeuQuant's sampling speed for a frame's palette (1 best, 30 fastest).
const GIF_QUANTIZE_SPEED: i32 = 10;

/// An animated GIF built frame by frame in memory, playing in real time
/// (each frame lasts the steps between two drawn states).
pub struct GifWriter {
    width: u16,
    height: u16,
    delay: u16,
    encoder: gif::Encoder<Vec<u8>>,
    frames: usize,
}

impl GifWriter {
    /// A GIF of `width` x `height` frames, one every `every` control steps,
    /// looping.
    pub fn new(width: u32, height: u32, every: usize) -> Result<Self> {
        Self::with_delay(width, height, (STEP_CENTISECONDS * every) as u64)
    }

    /// A looping GIF whose frames last `centiseconds` each.
    pub fn with_delay(width: u32, height: u32, centiseconds: u64) -> Result<Self> {
        let (w, h) = (
            u16::try_from(width).context("a GIF frame is at most 65535 pixels wide")?,
            u16::try_from(height).context("a GIF frame is at most 65535 pixels high")?,
        );
        let mut encoder = gif::Encoder::new(Vec::new(), w, h, &[])?;
        encoder.set_repeat(gif::Repeat::Infinite)?;
        Ok(Self {
            width: w,
            height: h,
            delay: centiseconds.min(u64::from(u16::MAX)) as u16,
            encoder,
            frames: 0,
        })
    }

    /// Adds an RGB frame (rows top to bottom), with its own palette.
    pub fn push(&mut self, rgb: &[u8]) -> Result<()> {
        let expected = usize::from(self.width) * usize::from(self.height) * 3;
        if rgb.len() != expected {
            bail!("a GIF frame has {} bytes, expected {expected}", rgb.len());
        }
        let mut frame =
            gif::Frame::from_rgb_speed(self.width, self.height, rgb, GIF_QUANTIZE_SPEED);
        frame.delay = self.delay;
        self.encoder.write_frame(&frame)?;
        self.frames += 1;
        Ok(())
    }

    /// The finished GIF's bytes (with its trailer).
    pub fn finish(self) -> Result<Vec<u8>> {
        if self.frames == 0 {
            bail!("a GIF needs at least one frame");
        }
        Ok(self.encoder.into_inner()?)
    }

    /// Writes the GIF to `path`.
    pub fn save(self, path: &Path) -> Result<()> {
        let bytes = self.finish()?;
        std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
    }
}

/// One contact-sheet tile: a frame and its caption.
pub struct Tile<'a> {
    pub rgb: &'a [u8],
    pub caption: String,
    /// Caption drawn in green (goal holds) rather than black.
    pub success: bool,
}

/// Frames side by side in rows of [`SHEET_COLUMNS`], each under its caption.
pub struct ContactSheet {
    tile: (u32, u32),
    size: (u32, u32),
    rgb: Vec<u8>,
    captions: Vec<(String, bool, (i32, i32))>,
    placed: u32,
    capacity: u32,
}

impl ContactSheet {
    /// Sheet size in pixels for `tiles` tiles of `width` x `height`.
    pub fn size_for(width: u32, height: u32, tiles: usize) -> (u32, u32) {
        let tiles = tiles.max(1) as u32;
        let cols = tiles.min(SHEET_COLUMNS);
        let rows = tiles.div_ceil(cols);
        (
            cols * width + (cols + 1) * SHEET_PAD,
            rows * (height + CAPTION_HEIGHT) + (rows + 1) * SHEET_PAD,
        )
    }

    /// An empty (white) sheet for `tiles` tiles of `width` x `height`.
    pub fn new(width: u32, height: u32, tiles: usize) -> Self {
        let size = Self::size_for(width, height, tiles);
        Self {
            tile: (width, height),
            size,
            rgb: vec![255; (size.0 * size.1 * 3) as usize],
            captions: Vec::new(),
            placed: 0,
            capacity: tiles as u32,
        }
    }

    /// Places the next tile.
    pub fn push(&mut self, tile: Tile) -> Result<()> {
        let (w, h) = self.tile;
        if self.placed >= self.capacity {
            bail!("the contact sheet holds {} tiles", self.capacity);
        }
        if tile.rgb.len() != (w * h * 3) as usize {
            bail!(
                "a tile has {} bytes, expected {}",
                tile.rgb.len(),
                w * h * 3
            );
        }
        let cols = self.capacity.clamp(1, SHEET_COLUMNS);
        let (col, row) = (self.placed % cols, self.placed / cols);
        let x0 = SHEET_PAD + col * (w + SHEET_PAD);
        let y0 = SHEET_PAD + row * (h + CAPTION_HEIGHT + SHEET_PAD);
        let stride = (self.size.0 * 3) as usize;
        for y in 0..h as usize {
            let dst = (y0 + CAPTION_HEIGHT) as usize + y;
            let at = dst * stride + (x0 * 3) as usize;
            let src = y * (w * 3) as usize;
            self.rgb[at..at + (w * 3) as usize]
                .copy_from_slice(&tile.rgb[src..src + (w * 3) as usize]);
        }
        self.captions
            .push((tile.caption, tile.success, (x0 as i32 + 2, y0 as i32 + 2)));
        self.placed += 1;
        Ok(())
    }

    /// Draws the captions and writes the sheet as PNG.
    pub fn save(mut self, path: &Path) -> Result<()> {
        crate::plot::register_font();
        {
            let backend = BitMapBackend::with_buffer(&mut self.rgb, self.size);
            let area = backend.into_drawing_area();
            for (text, success, at) in &self.captions {
                let color = if *success {
                    RGBColor(0, 130, 40)
                } else {
                    BLACK
                };
                let style = ("sans-serif", CAPTION_HEIGHT as f64 - 4.0)
                    .into_font()
                    .color(&color);
                area.draw(&Text::new(text.as_str(), *at, style))
                    .map_err(|e| anyhow!("caption: {e:?}"))?;
            }
            area.present().map_err(|e| anyhow!("caption: {e:?}"))?;
        }
        write_png(path, self.size.0, self.size.1, &self.rgb)
    }
}

/// Writes an RGB image as PNG.
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sheet_lays_its_tiles_in_rows_of_six() {
        let (w, h) = (10, 8);
        assert_eq!(
            ContactSheet::size_for(w, h, 3),
            (3 * 10 + 4 * SHEET_PAD, 8 + CAPTION_HEIGHT + 2 * SHEET_PAD)
        );
        assert_eq!(
            ContactSheet::size_for(w, h, 7).1,
            2 * (8 + CAPTION_HEIGHT) + 3 * SHEET_PAD
        );
        let mut sheet = ContactSheet::new(w, h, 2);
        let red = [200u8, 0, 0].repeat((w * h) as usize);
        sheet
            .push(Tile {
                rgb: &red,
                caption: "a".into(),
                success: false,
            })
            .unwrap();
        sheet
            .push(Tile {
                rgb: &red,
                caption: "b".into(),
                success: true,
            })
            .unwrap();
        assert!(sheet
            .push(Tile {
                rgb: &red,
                caption: "c".into(),
                success: true
            })
            .is_err());
        // The second tile's top-left pixel is red, the padding white.
        let stride = (sheet.size.0 * 3) as usize;
        let at = |x: u32, y: u32| &sheet.rgb[y as usize * stride + x as usize * 3..][..3];
        let (x, y) = (SHEET_PAD * 2 + w, SHEET_PAD + CAPTION_HEIGHT);
        assert_eq!(at(x, y), [200, 0, 0]);
        assert_eq!(at(x - 1, y), [255, 255, 255]);
    }

    #[test]
    fn a_gif_counts_its_frames_and_refuses_a_wrong_size() {
        let mut gif = GifWriter::new(4, 2, 1).unwrap();
        gif.push(&[10u8; 24]).unwrap();
        gif.push(&[200u8; 24]).unwrap();
        assert!(gif.push(&[0u8; 10]).is_err());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.gif");
        gif.save(&path).unwrap();
        let decoder = gif::DecodeOptions::new();
        let mut reader = decoder
            .read_info(std::fs::File::open(&path).unwrap())
            .unwrap();
        let mut n = 0;
        while reader.read_next_frame().unwrap().is_some() {
            n += 1;
        }
        assert_eq!(n, 2);
    }
}
