//! Animated GIF output of a sequence of canvases (global palette = the shared palette, so
//! frames are written as they are, without quantisation).

use super::RenderError;
use super::canvas::{Canvas, palette};
use std::io::BufWriter;
use std::path::Path;

/// Encodes `frames` as a looping animation into `w`, each shown `delay_cs` hundredths of a
/// second (the last one three times as long, so the end of an episode is visible).
pub fn encode_gif<W: std::io::Write>(frames: &[Canvas], delay_cs: u16, w: W) -> Result<(), String> {
    let first = frames.first().ok_or("no frames")?;
    if frames
        .iter()
        .any(|f| (f.width, f.height) != (first.width, first.height))
    {
        return Err("frames differ in size".into());
    }
    let (width, height) = (
        u16::try_from(first.width).map_err(|_| "frame wider than 65535 pixels")?,
        u16::try_from(first.height).map_err(|_| "frame taller than 65535 pixels")?,
    );
    let mut enc = ::gif::Encoder::new(w, width, height, &palette()).map_err(|e| e.to_string())?;
    enc.set_repeat(::gif::Repeat::Infinite)
        .map_err(|e| e.to_string())?;
    for (k, f) in frames.iter().enumerate() {
        let mut frame = ::gif::Frame::from_indexed_pixels(width, height, f.pixels.clone(), None);
        frame.delay = if k + 1 == frames.len() {
            3 * delay_cs
        } else {
            delay_cs
        };
        enc.write_frame(&frame).map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// Writes `frames` to the GIF file `path`.
pub fn write_gif(frames: &[Canvas], delay_cs: u16, path: &Path) -> Result<(), RenderError> {
    if frames.is_empty() {
        return Err(RenderError::Frames {
            reason: "an animation needs at least one frame".into(),
        });
    }
    let file = std::fs::File::create(path).map_err(|source| RenderError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    encode_gif(frames, delay_cs, BufWriter::new(file)).map_err(|message| RenderError::Gif {
        path: path.to_path_buf(),
        message,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::canvas::color;

    #[test]
    fn gif_holds_every_frame_with_its_pixels() {
        let mut a = Canvas::new(6, 4, color::BACKGROUND);
        let mut b = a.clone();
        a.fill_rect(0, 0, 2, 2, color::AGENT);
        b.fill_rect(3, 1, 6, 4, color::LAVA);
        let mut bytes = Vec::new();
        encode_gif(&[a.clone(), b.clone()], 20, &mut bytes).unwrap();
        let mut opts = ::gif::DecodeOptions::new();
        opts.set_color_output(::gif::ColorOutput::Indexed);
        let mut dec = opts.read_info(std::io::Cursor::new(bytes)).unwrap();
        let f1 = dec.read_next_frame().unwrap().unwrap().clone();
        assert_eq!(&f1.buffer[..], &a.pixels[..]);
        assert_eq!(f1.delay, 20);
        let f2 = dec.read_next_frame().unwrap().unwrap().clone();
        assert_eq!(&f2.buffer[..], &b.pixels[..]);
        assert_eq!(f2.delay, 60);
        assert!(dec.read_next_frame().unwrap().is_none());
        assert!(encode_gif(&[], 20, &mut Vec::new()).is_err());
        let c = Canvas::new(5, 4, 0);
        assert!(encode_gif(&[a, c], 20, &mut Vec::new()).is_err());
    }
}
