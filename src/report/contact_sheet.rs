//! A contact sheet like the paper's image-sequence table: one column per time, a VIS row and a
//! TIR row, each image shrunk by area averaging, labelled with the time in minutes.

use plotters::prelude::*;

use crate::imgproc::image::GrayU8;

/// Width of one thumbnail, px.
pub const THUMB_WIDTH: usize = 192;
const LABEL_H: usize = 22;
const ROW_LABEL_W: usize = 44;
const GAP: usize = 4;

/// One column of the sheet.
pub struct Column<'a> {
    pub minutes: f64,
    pub vis: Option<&'a GrayU8>,
    pub tir: Option<&'a GrayU8>,
}

/// `img` shrunk to `w` columns (height in proportion) by averaging each output pixel's footprint.
fn shrink(img: &GrayU8, w: usize) -> GrayU8 {
    let h = ((img.height() * w) as f64 / img.width() as f64)
        .round()
        .max(1.0) as usize;
    let mut out = GrayU8::new(w, h);
    let (sx, sy) = (
        img.width() as f64 / w as f64,
        img.height() as f64 / h as f64,
    );
    for y in 0..h {
        let (y0, y1) = (
            (y as f64 * sy) as usize,
            (((y + 1) as f64 * sy) as usize)
                .min(img.height())
                .max((y as f64 * sy) as usize + 1),
        );
        for x in 0..w {
            let (x0, x1) = (
                (x as f64 * sx) as usize,
                (((x + 1) as f64 * sx) as usize)
                    .min(img.width())
                    .max((x as f64 * sx) as usize + 1),
            );
            let mut sum = 0u32;
            for yy in y0..y1 {
                for xx in x0..x1 {
                    sum += img.get(xx, yy) as u32;
                }
            }
            let n = ((y1 - y0) * (x1 - x0)) as u32;
            out.set(x, y, ((sum + n / 2) / n) as u8);
        }
    }
    out
}

/// Lays out the sheet. Rows without any image are left out.
pub fn contact_sheet(columns: &[Column]) -> GrayU8 {
    let rows: Vec<(&str, Vec<Option<GrayU8>>)> = [
        (
            "VIS",
            columns
                .iter()
                .map(|c| c.vis.map(|i| shrink(i, THUMB_WIDTH)))
                .collect::<Vec<_>>(),
        ),
        (
            "TIR",
            columns
                .iter()
                .map(|c| c.tir.map(|i| shrink(i, THUMB_WIDTH)))
                .collect(),
        ),
    ]
    .into_iter()
    .filter(|(_, imgs)| imgs.iter().any(Option::is_some))
    .collect();
    let row_h: Vec<usize> = rows
        .iter()
        .map(|(_, imgs)| imgs.iter().flatten().map(|i| i.height()).max().unwrap_or(0))
        .collect();
    let width = ROW_LABEL_W + columns.len() * (THUMB_WIDTH + GAP) + GAP;
    let height = LABEL_H + row_h.iter().map(|h| h + GAP).sum::<usize>() + GAP;
    // Draw labels into an RGB buffer with plotters, then paste the thumbnails.
    let mut rgb = vec![24u8; width * height * 3];
    {
        crate::report::plots::register_font();
        let root =
            BitMapBackend::with_buffer(&mut rgb, (width as u32, height as u32)).into_drawing_area();
        let style = ("sans-serif", 15)
            .into_font()
            .color(&RGBColor(230, 230, 230));
        for (i, c) in columns.iter().enumerate() {
            let x = ROW_LABEL_W + GAP + i * (THUMB_WIDTH + GAP);
            // A label that cannot be drawn leaves the sheet without it; the images still count.
            let _ = root.draw_text(&format!("{:.1} min", c.minutes), &style, (x as i32 + 4, 3));
        }
        let mut y = LABEL_H;
        for ((name, _), h) in rows.iter().zip(&row_h) {
            let _ = root.draw_text(name, &style, (6, (y + h / 2) as i32 - 8));
            y += h + GAP;
        }
        let _ = root.present();
    }
    let mut sheet = GrayU8::new(width, height);
    for (p, px) in sheet.data_mut().iter_mut().zip(rgb.chunks(3)) {
        *p = px[0];
    }
    let mut y = LABEL_H;
    for ((_, imgs), h) in rows.iter().zip(&row_h) {
        for (i, img) in imgs.iter().enumerate() {
            let Some(img) = img else { continue };
            let x0 = ROW_LABEL_W + GAP + i * (THUMB_WIDTH + GAP);
            for yy in 0..img.height() {
                for xx in 0..img.width() {
                    sheet.set(x0 + xx, y + yy, img.get(xx, yy));
                }
            }
        }
        y += h + GAP;
    }
    sheet
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shrink_averages_and_the_sheet_holds_every_thumbnail() {
        let mut img = GrayU8::new(8, 4);
        for y in 0..4 {
            for x in 0..8 {
                img.set(x, y, if x < 4 { 0 } else { 200 });
            }
        }
        let s = shrink(&img, 2);
        assert_eq!((s.width(), s.height()), (2, 1));
        assert_eq!((s.get(0, 0), s.get(1, 0)), (0, 200));

        let vis = GrayU8::filled(1024, 1024, 255);
        let tir = GrayU8::filled(640, 512, 128);
        let cols = [
            Column {
                minutes: 0.0,
                vis: Some(&vis),
                tir: Some(&tir),
            },
            Column {
                minutes: 11.5,
                vis: Some(&vis),
                tir: None,
            },
        ];
        let sheet = contact_sheet(&cols);
        assert_eq!(sheet.width(), ROW_LABEL_W + 2 * (THUMB_WIDTH + GAP) + GAP);
        // The first VIS thumbnail is white, the first TIR one mid-grey, the missing TIR cell dark.
        let x = ROW_LABEL_W + GAP + 10;
        assert_eq!(sheet.get(x, LABEL_H + 10), 255);
        let tir_y = LABEL_H + THUMB_WIDTH + GAP + 10;
        assert_eq!(sheet.get(x, tir_y), 128);
        assert_eq!(sheet.get(x + THUMB_WIDTH + GAP, tir_y), 24);
        // Labels were drawn: some pixel of the label band is bright.
        assert!((0..sheet.width()).any(|x| (0..LABEL_H).any(|y| sheet.get(x, y) > 150)));
    }
}
