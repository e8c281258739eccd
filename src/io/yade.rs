//! YADE sphere text (`.yade`): one line `x y z r` per disk (`z = 0`, SI
//! units), in placement order, after `#` comment lines. This is the
//! `x_y_z_r` format of `yade.ymport.text` / `ymport.textExt` (which skip
//! lines starting with `#`); the file has no blank lines, which `ymport.text`
//! would trip over.

use std::io::Write;

use crate::bed::Bed;

/// Writes the `x y z r` table.
pub fn write(bed: &Bed, w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(
        w,
        "# granpack {} bed, seed {}, model {}, {} disks; SI units (m)",
        bed.provenance.version,
        bed.provenance.seed,
        bed.model.name(),
        bed.disks.len()
    )?;
    writeln!(
        w,
        "# container: floor y = 0, walls x = 0 and x = {:?}, open top; z = 0 (2D bed)",
        bed.container.width
    )?;
    writeln!(
        w,
        "# format x_y_z_r: yade.ymport.text(FILE) or ymport.textExt(FILE, 'x_y_z_r')"
    )?;
    for d in &bed.disks {
        writeln!(w, "{:?} {:?} 0.0 {:?}", d.x, d.y, d.r)?;
    }
    Ok(())
}
