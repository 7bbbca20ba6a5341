//! PNG output of a canvas (indexed colour with the shared palette) and of RGB images.

use super::RenderError;
use super::canvas::{Canvas, palette};
use std::io::BufWriter;
use std::path::Path;

/// Encodes `canvas` as an indexed PNG into `w`.
pub fn encode_png<W: std::io::Write>(canvas: &Canvas, w: W) -> Result<(), ::png::EncodingError> {
    let mut enc = ::png::Encoder::new(w, canvas.width as u32, canvas.height as u32);
    enc.set_color(::png::ColorType::Indexed);
    enc.set_depth(::png::BitDepth::Eight);
    enc.set_palette(palette());
    let mut writer = enc.write_header()?;
    writer.write_image_data(&canvas.pixels)?;
    writer.finish()
}

/// Writes `canvas` to the PNG file `path`.
pub fn write_png(canvas: &Canvas, path: &Path) -> Result<(), RenderError> {
    let file = std::fs::File::create(path).map_err(|source| RenderError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    encode_png(canvas, BufWriter::new(file)).map_err(|e| RenderError::Png {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Writes `width × height` RGB bytes (row-major, top row first) to the PNG file `path` (the
/// figures, whose text is anti-aliased and so not in the palette).
pub fn write_rgb_png(
    width: usize,
    height: usize,
    rgb: &[u8],
    path: &Path,
) -> Result<(), RenderError> {
    let file = std::fs::File::create(path).map_err(|source| RenderError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let png_error = |e: ::png::EncodingError| RenderError::Png {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut enc = ::png::Encoder::new(BufWriter::new(file), width as u32, height as u32);
    enc.set_color(::png::ColorType::Rgb);
    enc.set_depth(::png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(png_error)?;
    writer.write_image_data(rgb).map_err(png_error)?;
    writer.finish().map_err(png_error)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::canvas::color;

    #[test]
    fn png_round_trips_pixels_and_palette() {
        let mut c = Canvas::new(7, 5, color::BACKGROUND);
        c.fill_rect(1, 1, 4, 3, color::LAVA);
        let mut bytes = Vec::new();
        encode_png(&c, &mut bytes).unwrap();
        let mut reader = ::png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (7, 5));
        assert_eq!(info.color_type, ::png::ColorType::Indexed);
        assert_eq!(&buf[..info.buffer_size()], &c.pixels[..]);
        let pal = reader.info().palette.as_ref().unwrap();
        assert_eq!(&pal[..], &palette()[..]);
    }
}
