//! CSV tables of a bed: one row per disk, one row per contact.

use std::io::Write;

use crate::bed::Bed;

/// Writes `id,x,y,r,m,support_left,support_right[,theta]`.
pub fn write_disks(bed: &Bed, w: &mut dyn Write) -> std::io::Result<()> {
    let with_theta = bed.disks.iter().any(|d| d.theta.is_some());
    writeln!(
        w,
        "id,x,y,r,m,support_left,support_right{}",
        if with_theta { ",theta" } else { "" }
    )?;
    let name = |s: &crate::bed::Support| match s {
        crate::bed::Support::Disk(j) => j.to_string(),
        crate::bed::Support::Wall(wall) => wall.name().to_string(),
    };
    for (k, d) in bed.disks.iter().enumerate() {
        write!(
            w,
            "{k},{:?},{:?},{:?},{:?},{},{}",
            d.x,
            d.y,
            d.r,
            d.m,
            name(&d.supports[0]),
            name(&d.supports[1])
        )?;
        if with_theta {
            write!(w, ",{:?}", d.theta.unwrap_or(0.0))?;
        }
        writeln!(w)?;
    }
    Ok(())
}

/// Writes `i,j,overlap,force,tangential`; wall contacts have `j` = the wall name.
pub fn write_contacts(bed: &Bed, w: &mut dyn Write) -> std::io::Result<()> {
    writeln!(w, "i,j,overlap,force,tangential")?;
    for c in &bed.contacts {
        writeln!(
            w,
            "{},{},{:?},{:?},{:?}",
            c.i, c.j, c.overlap, c.force, c.tangential
        )?;
    }
    for c in &bed.wall_contacts {
        writeln!(
            w,
            "{},{},{:?},{:?},{:?}",
            c.i,
            c.wall.name(),
            c.overlap,
            c.force,
            c.tangential
        )?;
    }
    Ok(())
}
