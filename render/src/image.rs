//! A rendered picture (RGBA, rows top to bottom): its pixels, and its files, a PNG or a
//! looping animated GIF of several.

use std::path::Path;

use crate::{Colour, RenderError};

/// A rendered picture: RGBA, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgba: Vec<u8>,
}

impl Image {
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 4 * (y * self.width + x) as usize;
        [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2]]
    }

    /// The pixels of exactly `colour` (as 8-bit).
    pub fn find(&self, colour: Colour) -> Vec<[u32; 2]> {
        let c = rgb8(colour);
        (0..self.height).flat_map(|y| (0..self.width).map(move |x| [x, y])).filter(|&[x, y]| self.pixel(x, y) == c).collect()
    }

    pub fn save_png(&self, path: &Path) -> Result<(), RenderError> {
        let err = |e: &dyn std::fmt::Display| RenderError::Write { path: path.display().to_string(), message: e.to_string() };
        let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| err(&e))?);
        let mut enc = png::Encoder::new(file, self.width, self.height);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header().and_then(|mut w| w.write_image_data(&self.rgba)).map_err(|e| err(&e))
    }
}

/// 8-bit RGB of a colour, as the renderer writes it.
pub fn rgb8(c: Colour) -> [u8; 3] {
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// An animated GIF of `frames` (all one size), `delay_cs` hundredths of a second each, looping.
pub fn save_gif(path: &Path, frames: &[Image], delay_cs: u16) -> Result<(), RenderError> {
    let err = |e: &dyn std::fmt::Display| RenderError::Write { path: path.display().to_string(), message: e.to_string() };
    let Some(first) = frames.first() else { return Err(err(&"no frames")) };
    let (w, h) = (first.width as u16, first.height as u16);
    let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(|e| err(&e))?);
    let mut enc = gif::Encoder::new(file, w, h, &[]).map_err(|e| err(&e))?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(|e| err(&e))?;
    for f in frames {
        let mut rgba = f.rgba.clone();
        let mut frame = gif::Frame::from_rgba_speed(w, h, &mut rgba, 10);
        frame.delay = delay_cs;
        enc.write_frame(&frame).map_err(|e| err(&e))?;
    }
    Ok(())
}
