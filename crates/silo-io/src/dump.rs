//! Snapshots in LAMMPS dump text (`dump custom` with `dump_modify time yes`), which OVITO opens
//! and maps by column name.

use silo_dem::GrainState;

/// The dump text of one snapshot: `time` [s], `step`, silo `width` [cm], base height `base_z`
/// [cm] and the grains. The silo's z is OVITO's y and the out-of-plane coordinate is 0; `f` is
/// the net force m·a on a grain (contacts and gravity) [dyn]; `type` is 1 for every grain.
pub fn lammps_dump(time: f64, step: u64, width: f64, base_z: f64, g: &GrainState) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    let zmax =
        g.z.iter()
            .zip(&g.radius)
            .map(|(z, r)| z + r)
            .fold(base_z + 1.0, f64::max);
    // Writing into a String cannot fail.
    let _ = write!(
        out,
        "ITEM: TIME\n{time}\nITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{}\n\
         ITEM: BOX BOUNDS ff ff pp\n0 {width}\n{base_z} {zmax}\n-0.5 0.5\n",
        g.len()
    );
    // The columns of LAMMPS `dump custom`: the first eleven in the order silo has always
    // written, then type, mass and omegaz.
    out += "ITEM: ATOMS id radius x y z vx vy vz fx fy fz type mass omegaz\n";
    for i in 0..g.len() {
        let (fx, fz) = (g.mass[i] * g.ax[i], g.mass[i] * g.az[i]);
        let _ = writeln!(
            out,
            "{} {} {} {} 0 {} {} 0 {fx} {fz} 0 1 {} {}",
            i + 1,
            g.radius[i],
            g.x[i],
            g.z[i],
            g.vx[i],
            g.vz[i],
            g.mass[i],
            g.omega[i]
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dump_has_the_lammps_layout_and_the_net_force() {
        let g = GrainState {
            x: vec![1.0, 3.0],
            z: vec![0.5, 2.0],
            theta: vec![0.0; 2],
            vx: vec![0.1, 0.0],
            vz: vec![-0.2, 0.0],
            omega: vec![0.0, 4.0],
            ax: vec![0.0, 1.0],
            az: vec![-981.0, 0.0],
            alpha: vec![0.0; 2],
            radius: vec![0.5, 0.25],
            mass: vec![2.0, 0.5],
            inertia: vec![0.25, 0.015625],
        };
        let d = lammps_dump(0.125, 42, 20.0, 0.0, &g);
        let lines: Vec<&str> = d.lines().collect();
        assert_eq!(
            &lines[..8],
            [
                "ITEM: TIME",
                "0.125",
                "ITEM: TIMESTEP",
                "42",
                "ITEM: NUMBER OF ATOMS",
                "2",
                "ITEM: BOX BOUNDS ff ff pp",
                "0 20"
            ]
        );
        // Box top: the highest grain top, at least 1 cm above the base.
        assert_eq!(lines[8], "0 2.25");
        let cols: Vec<&str> = lines[10].split_whitespace().skip(2).collect();
        let row: Vec<&str> = lines[11].split_whitespace().collect();
        assert_eq!(cols.len(), row.len());
        let get = |name: &str, r: &[&str]| {
            r[cols.iter().position(|c| *c == name).unwrap()]
                .parse::<f64>()
                .unwrap()
        };
        assert_eq!(get("fy", &row), -1962.0, "net force m·a on grain 1, z as y");
        assert_eq!(get("y", &row), 0.5);
        assert_eq!(get("mass", &row), 2.0);
        let row2: Vec<&str> = lines[12].split_whitespace().collect();
        assert_eq!(get("omegaz", &row2), 4.0);
        assert_eq!(get("id", &row2), 2.0);
        assert_eq!(lines.len(), 13);
    }
}
