//! Writing the table file (DESIGN.md §4; the layout is
//! [`ibt_runtime::table`]): the controller data and the regions of an
//! [`Explicit`] law, to a temporary name and then renamed.

use super::Explicit;
use crate::sets::design::{to_matrix, Design};
use crate::system::System;
use ibt_runtime::table::{Body, Table, WireCheck, WireMatrix, WireRegion};
use nalgebra::{DMatrix, DVector};
use std::path::Path;

fn wire(m: &DMatrix<f64>) -> WireMatrix {
    WireMatrix::from_matrix(&to_matrix(m))
}

fn vec(v: &DVector<f64>) -> Vec<f64> {
    v.iter().copied().collect()
}

/// The body of the table of `e` (built for `sys` with sets `d`).
pub fn body(sys: &System, d: &Design, e: &Explicit) -> Body {
    let data = d.controller_data(sys);
    Body {
        system: sys.name.clone(),
        a: WireMatrix::from_matrix(&data.a),
        b: WireMatrix::from_matrix(&data.b),
        k: WireMatrix::from_matrix(&data.k),
        fv: WireMatrix::from_matrix(data.outer.f()),
        fo: WireMatrix::from_matrix(data.inner.f()),
        fu: WireMatrix::from_matrix(&data.fu),
        gu: data.gu.clone(),
        qg: WireMatrix::from_matrix(&data.qg),
        regions: e
            .regions
            .iter()
            .map(|r| WireRegion {
                h: wire(r.region.f()),
                g: vec(r.region.g()),
                centre: vec(&r.centre),
                c_law: vec(&r.c_law),
                c_offset: r.c_offset,
                rho_law: wire(&r.rho_law),
                rho_offset: vec(&r.rho_offset),
                w_law: wire(&r.w_law),
                w_offset: vec(&r.w_offset),
            })
            .collect(),
        tree: e.tree.clone(),
        checks: e
            .checks
            .iter()
            .map(|c| WireCheck {
                name: c.name.to_string(),
                ok: c.ok,
                excess: c.excess,
            })
            .collect(),
    }
}

/// Encodes `body` and writes it to `path` (a temporary name, then renamed:
/// never a half-written table). Returns the file's size.
pub fn write(path: &Path, body: &Body) -> Result<usize, String> {
    let bytes = Table::encode(body).map_err(|e| e.to_string())?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, &bytes).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(bytes.len())
}
