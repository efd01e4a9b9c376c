//! Writing the table file (DESIGN.md §4; the layout is
//! [`ibt_runtime::table`]): the controller data and the regions of an
//! [`Explicit`] law, to a temporary name and then renamed.

use super::Explicit;
use crate::sets::design::{to_matrix, Design};
use crate::system::System;
use ibt_runtime::table::{Body, Table, WireCheck, WireMatrix, WireRegion};
use nalgebra::{DMatrix, DVector};
use std::collections::HashMap;
use std::path::Path;

fn wire(m: &DMatrix<f64>) -> WireMatrix {
    WireMatrix::from_matrix(&to_matrix(m))
}

fn vec(v: &DVector<f64>) -> Vec<f64> {
    v.iter().copied().collect()
}

/// The regions on the wire, their rows as indices into one plane list:
/// rows that [`super::planes::share`] made one hyperplane are one plane,
/// stored once (in the sign that makes its first nonzero scaled entry
/// positive), each region's row `±(index + 1)`.
fn shared_rows(e: &Explicit, d: &Design) -> (Vec<f64>, Vec<WireRegion>, Vec<i32>) {
    let sigma = crate::geometry::hull::extent(&d.outer_vertices.vertices);
    let mut planes: Vec<f64> = Vec::new();
    let mut index: HashMap<Vec<u64>, i32> = HashMap::new();
    let mut id_of = |a: &DVector<f64>, b: f64| {
        let sign = super::planes::orientation(a, &sigma);
        let plane: Vec<f64> = a.iter().map(|x| sign * x).chain([sign * b]).collect();
        let key: Vec<u64> = plane.iter().map(|x| x.to_bits()).collect();
        let id = *index.entry(key).or_insert_with(|| {
            planes.extend(&plane);
            (planes.len() / plane.len()) as i32
        });
        if sign < 0.0 {
            -id
        } else {
            id
        }
    };
    let regions = e
        .regions
        .iter()
        .map(|r| WireRegion {
            rows: (0..r.region.rows())
                .map(|i| id_of(&r.region.f().row(i).transpose(), r.region.g()[i]))
                .collect(),
            centre: vec(&r.centre),
            c_law: vec(&r.c_law),
            c_offset: r.c_offset,
            rho_law: wire(&r.rho_law),
            rho_offset: vec(&r.rho_offset),
            w_law: wire(&r.w_law),
            w_offset: vec(&r.w_offset),
            affine: r.affine,
        })
        .collect();
    // The tree splits on the regions' facets: the same planes.
    let dim = e.regions.first().map_or(0, |r| r.region.dim());
    let tree_planes = e
        .tree
        .planes
        .chunks_exact(dim + 1)
        .map(|p| id_of(&DVector::from_column_slice(&p[..dim]), p[dim]))
        .collect();
    (planes, regions, tree_planes)
}

/// The body of the table of `e` (built for `sys` with sets `d`).
pub fn body(sys: &System, d: &Design, e: &Explicit) -> Body {
    let data = d.controller_data(sys);
    let (planes, regions, tree_planes) = shared_rows(e, d);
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
        planes,
        regions,
        tree: ibt_runtime::locate::LocateTree {
            planes: Vec::new(),
            ..e.tree.clone()
        },
        tree_planes,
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
