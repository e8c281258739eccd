//! SVG picture of a bed: walls, disks coloured by radius, optionally the
//! contact forces as lines whose width follows the force (force chains).

use std::io::Write;

use crate::bed::Bed;

/// What to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct SvgOptions {
    /// Picture width in pixels.
    pub width_px: f64,
    /// Draw contact forces as lines (width ~ force).
    pub forces: bool,
    /// Title line drawn above the bed (empty: none).
    pub title: String,
}

impl Default for SvgOptions {
    fn default() -> Self {
        SvgOptions {
            width_px: 800.0,
            forces: false,
            title: String::new(),
        }
    }
}

/// Viridis-like colour ramp, `t` in [0, 1].
fn ramp(t: f64) -> (u8, u8, u8) {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = t.clamp(0.0, 1.0) * 4.0;
    let k = (t.floor() as usize).min(3);
    let f = t - k as f64;
    let (a, b) = (STOPS[k], STOPS[k + 1]);
    let mix = |x: f64, y: f64| (x + f * (y - x)).round() as u8;
    (mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Writes the picture. Coordinates: 1 m = `width_px / W` px, y up.
pub fn write(bed: &Bed, opt: &SvgOptions, w: &mut dyn Write) -> std::io::Result<()> {
    let wm = bed.container.width;
    let top = bed
        .disks
        .iter()
        .map(|d| d.y + d.r)
        .fold(0.0, f64::max)
        .max(0.1 * wm);
    let scale = opt.width_px / wm;
    let margin = 10.0;
    let title_h = if opt.title.is_empty() { 0.0 } else { 24.0 };
    let (pw, ph) = (
        opt.width_px + 2.0 * margin,
        top * scale * 1.05 + 2.0 * margin + title_h + 16.0,
    );
    let ox = margin;
    let oy = ph - margin - 16.0; // y = 0 of the bed
    let px = |x: f64| ox + x * scale;
    let py = |y: f64| oy - y * scale;
    writeln!(
        w,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{pw:.0}" height="{ph:.0}" viewBox="0 0 {pw:.2} {ph:.2}">"#
    )?;
    writeln!(w, r#"<rect width="100%" height="100%" fill="white"/>"#)?;
    if !opt.title.is_empty() {
        writeln!(
            w,
            r#"<text x="{:.1}" y="17" font-family="sans-serif" font-size="14">{}</text>"#,
            margin,
            escape(&opt.title)
        )?;
    }
    let (rmin, rmax) = bed.disks.iter().fold((f64::INFINITY, 0.0f64), |(a, b), d| {
        (a.min(d.r), b.max(d.r))
    });
    let span = (rmax - rmin).max(f64::MIN_POSITIVE);
    writeln!(w, r#"<g stroke="black" stroke-width="0.3">"#)?;
    for d in &bed.disks {
        let (r, g, b) = ramp((d.r - rmin) / span);
        writeln!(
            w,
            r#"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="rgb({r},{g},{b})"/>"#,
            px(d.x),
            py(d.y),
            d.r * scale
        )?;
    }
    writeln!(w, "</g>")?;
    if opt.forces {
        let fmax = bed
            .contacts
            .iter()
            .map(|c| c.force)
            .chain(bed.wall_contacts.iter().map(|c| c.force))
            .fold(0.0, f64::max);
        if fmax > 0.0 {
            let lw = |f: f64| 0.2 + 4.0 * (f / fmax);
            writeln!(w, r#"<g stroke="rgb(200,30,30)" stroke-linecap="round">"#)?;
            for c in bed.contacts.iter().filter(|c| c.force > 0.0) {
                let (a, b) = (&bed.disks[c.i], &bed.disks[c.j]);
                writeln!(
                    w,
                    r#"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke-width="{:.2}"/>"#,
                    px(a.x),
                    py(a.y),
                    px(b.x),
                    py(b.y),
                    lw(c.force)
                )?;
            }
            writeln!(w, "</g>")?;
        }
    }
    // Walls: left, bottom, right.
    let wall_top = py(top * 1.05);
    writeln!(
        w,
        r#"<polyline points="{:.2},{:.2} {:.2},{:.2} {:.2},{:.2} {:.2},{:.2}" fill="none" stroke="black" stroke-width="2"/>"#,
        px(0.0),
        wall_top,
        px(0.0),
        py(0.0),
        px(wm),
        py(0.0),
        px(wm),
        wall_top
    )?;
    writeln!(
        w,
        r#"<text x="{:.1}" y="{:.1}" font-family="sans-serif" font-size="11">{} disks, W = {:.4} m, r in [{:.3e}, {:.3e}] m, model {}</text>"#,
        margin,
        ph - 4.0,
        bed.disks.len(),
        wm,
        if rmin.is_finite() { rmin } else { 0.0 },
        rmax,
        bed.model.name()
    )?;
    writeln!(w, "</svg>")
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// One panel of [`write_panels`]: a bed drawn over the outlines of a
/// reference bed with the same disks (e.g. the stage-1 packing), each disk
/// coloured by its distance from its reference position.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// The bed drawn.
    pub bed: &'a Bed,
    /// The reference: same disks in the same order, drawn as grey outlines.
    pub reference: &'a Bed,
    /// Caption under the panel.
    pub caption: String,
}

/// Writes panels side by side (at most `columns` per row), sharing one
/// scale and one colour scale: the colour of a disk is its distance from
/// its reference position over the mean radius, from 0 (dark) to the
/// largest over all panels (light). `opt.width_px` is the width of a panel.
pub fn write_panels(
    panels: &[Panel],
    columns: usize,
    opt: &SvgOptions,
    w: &mut dyn Write,
) -> std::io::Result<()> {
    let columns = columns.clamp(1, panels.len().max(1));
    let rows = panels.len().div_ceil(columns).max(1);
    let wm = panels
        .iter()
        .map(|p| p.bed.container.width)
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let top = panels
        .iter()
        .flat_map(|p| p.bed.disks.iter().chain(&p.reference.disks))
        .map(|d| d.y + d.r)
        .fold(0.1 * wm, f64::max);
    let scale = opt.width_px / wm;
    let margin = 10.0;
    let title_h = if opt.title.is_empty() { 0.0 } else { 24.0 };
    let caption_h = 32.0;
    let (cell_w, cell_h) = (opt.width_px + 2.0 * margin, top * scale * 1.05 + caption_h);
    // Wide enough for the title and the colour legend (~6.5 px a character).
    let text_w = 6.5 * opt.title.len().max(95) as f64 + 2.0 * margin;
    let (pw, ph) = (
        (columns as f64 * cell_w).max(text_w),
        title_h + rows as f64 * cell_h + 2.0 * margin + 16.0,
    );
    let distance = |p: &Panel, k: usize| {
        let (a, b) = (&p.bed.disks[k], &p.reference.disks[k]);
        (a.x - b.x).hypot(a.y - b.y)
    };
    let rmean = |b: &Bed| {
        (b.disks.iter().map(|d| d.r).sum::<f64>() / b.disks.len().max(1) as f64)
            .max(f64::MIN_POSITIVE)
    };
    let umax = panels
        .iter()
        .flat_map(|p| {
            let r = rmean(p.reference);
            (0..p.bed.disks.len().min(p.reference.disks.len())).map(move |k| distance(p, k) / r)
        })
        .fold(0.0, f64::max);
    writeln!(
        w,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{pw:.0}" height="{ph:.0}" viewBox="0 0 {pw:.2} {ph:.2}">"#
    )?;
    writeln!(w, r#"<rect width="100%" height="100%" fill="white"/>"#)?;
    if !opt.title.is_empty() {
        writeln!(
            w,
            r#"<text x="{margin:.1}" y="17" font-family="sans-serif" font-size="14">{}</text>"#,
            escape(&opt.title)
        )?;
    }
    for (k, p) in panels.iter().enumerate() {
        let (col, row) = (k % columns, k / columns);
        let ox = col as f64 * cell_w + margin;
        let oy = title_h + row as f64 * cell_h + top * scale * 1.05;
        let px = |x: f64| ox + x * scale;
        let py = |y: f64| oy - y * scale;
        writeln!(
            w,
            r#"<g fill="none" stroke="rgb(170,170,170)" stroke-width="0.4">"#
        )?;
        for d in &p.reference.disks {
            writeln!(
                w,
                r#"<circle cx="{:.2}" cy="{:.2}" r="{:.2}"/>"#,
                px(d.x),
                py(d.y),
                d.r * scale
            )?;
        }
        writeln!(w, "</g>")?;
        let r = rmean(p.reference);
        writeln!(
            w,
            r#"<g stroke="black" stroke-width="0.3" fill-opacity="0.8">"#
        )?;
        for (i, d) in p.bed.disks.iter().enumerate() {
            let u = if i < p.reference.disks.len() {
                distance(p, i) / r
            } else {
                0.0
            };
            let (cr, cg, cb) = ramp(if umax > 0.0 { u / umax } else { 0.0 });
            writeln!(
                w,
                r#"<circle cx="{:.2}" cy="{:.2}" r="{:.2}" fill="rgb({cr},{cg},{cb})"/>"#,
                px(d.x),
                py(d.y),
                d.r * scale
            )?;
        }
        writeln!(w, "</g>")?;
        let wall_top = py(top * 1.05);
        let bw = p.bed.container.width;
        writeln!(
            w,
            r#"<polyline points="{:.2},{:.2} {:.2},{:.2} {:.2},{:.2} {:.2},{:.2}" fill="none" stroke="black" stroke-width="2"/>"#,
            px(0.0),
            wall_top,
            px(0.0),
            py(0.0),
            px(bw),
            py(0.0),
            px(bw),
            wall_top
        )?;
        writeln!(
            w,
            r#"<text x="{:.1}" y="{:.1}" font-family="sans-serif" font-size="11">{}</text>"#,
            ox,
            oy + 16.0,
            escape(&p.caption)
        )?;
    }
    writeln!(
        w,
        r#"<text x="{margin:.1}" y="{:.1}" font-family="sans-serif" font-size="11">colour: distance from the grey reference position, 0 (dark) to {umax:.3e} mean radii (light)</text>"#,
        ph - 4.0
    )?;
    writeln!(w, "</svg>")
}
