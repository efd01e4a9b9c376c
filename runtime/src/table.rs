//! The table file (DESIGN.md §4): what the generator writes and the runtime
//! loads.
//!
//! ```text
//! offset  size  field (little endian)
//!      0     8  magic "IBTTABLE"
//!      8     4  format version (u32), FORMAT_VERSION
//!     12     4  n, state dimension (u32)
//!     16     4  m, input dimension (u32)
//!     20     4  number of regions (u32)
//!     24     8  body length in bytes (u64)
//!     32     8  FNV-1a 64 checksum of the body (u64)
//!     40     …  body: postcard encoding of `Body`
//! ```
//!
//! The body holds the controller data (A, B, K, Fv, Fo, Fu, gu, Qg), the
//! hyperplanes of the regions' rows (each once), the regions `{θ : H θ ≤ h}`
//! (their rows as indices into those planes) with their affine laws (`c`
//! and `ρ`, centred at a point of the region, and `w` on the face of `Ωv`),
//! the point-location tree ([`crate::locate`], its splits indices into the
//! same planes) and
//! what the generator measured. Loading checks
//! the header, the checksum, then every dimension, index and number: a
//! truncated, corrupted, foreign or wrong-version file is an error, never a
//! panic.

use crate::controller::ControllerData;
use crate::locate::LocateTree;
use crate::matrix::{dot, unrolled, Matrix};
use crate::polytope::NormalizedPolytope;
use alloc::string::String;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

pub const MAGIC: [u8; 8] = *b"IBTTABLE";
/// Version 2 added the point-location tree; version 3 centres the laws in
/// `θ` (a `centre` per region), drops the affine `κ`, which the runtime
/// never evaluated, and stores each hyperplane once (regions' rows and the
/// tree's splits are indices into one plane list); version 4 marks the
/// regions whose `κ` is evaluated as the affine law `c`, `ρ` and `w`
/// compose (`affine`).
pub const FORMAT_VERSION: u32 = 4;
pub const HEADER_LEN: usize = 40;
/// Loading refuses tables beyond these (a corrupted count must not make
/// the decoder reserve gigabytes).
pub const MAX_DIM: u32 = crate::problem::MAX_STATE as u32;
pub const MAX_REGIONS: u32 = 10_000_000;

/// Why a table is refused.
#[derive(Debug, Clone, PartialEq)]
pub enum TableError {
    /// Shorter than its header or than the body length it states.
    Truncated { needed: usize, found: usize },
    /// Not a table file.
    BadMagic,
    /// A table of another format version.
    Version(u32),
    /// The body does not match its checksum.
    Checksum { stored: u64, computed: u64 },
    /// The body does not decode.
    Decode,
    /// Dimensions out of range or inconsistent; names the field.
    Inconsistent(&'static str),
    /// A NaN or an infinity; names the field.
    NonFinite(&'static str),
}

impl core::fmt::Display for TableError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TableError::Truncated { needed, found } => {
                write!(f, "table truncated: {needed} bytes needed, {found} found")
            }
            TableError::BadMagic => write!(f, "not an ibt table (bad magic number)"),
            TableError::Version(v) => write!(
                f,
                "table format version {v}, this build reads version {FORMAT_VERSION}"
            ),
            TableError::Checksum { stored, computed } => write!(
                f,
                "table body corrupted (checksum {computed:016x}, header says {stored:016x})"
            ),
            TableError::Decode => write!(f, "table body does not decode"),
            TableError::Inconsistent(what) => write!(f, "table inconsistent: `{what}`"),
            TableError::NonFinite(what) => write!(f, "table holds a non-finite number in `{what}`"),
        }
    }
}

/// FNV-1a, 64 bits: detects corruption (not tampering); no dependency.
pub fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A matrix on the wire: shape and row-major data, checked on loading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireMatrix {
    pub rows: u32,
    pub cols: u32,
    pub data: Vec<f64>,
}

impl WireMatrix {
    pub fn from_matrix(m: &Matrix) -> WireMatrix {
        WireMatrix {
            rows: m.rows() as u32,
            cols: m.cols() as u32,
            data: m.data().to_vec(),
        }
    }
    fn into_matrix(
        self,
        what: &'static str,
        rows: Option<usize>,
        cols: usize,
    ) -> Result<Matrix, TableError> {
        let r = self.rows as usize;
        if rows.is_some_and(|want| want != r) || self.cols as usize != cols {
            return Err(TableError::Inconsistent(what));
        }
        if !self.data.iter().all(|v| v.is_finite()) {
            return Err(TableError::NonFinite(what));
        }
        Matrix::from_row_major(r, cols, self.data).ok_or(TableError::Inconsistent(what))
    }
}

/// One region on the wire (see [`Region`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireRegion {
    /// The rows `H θ ≤ h`, each a plane of [`Body::planes`]: `±(index + 1)`,
    /// negative for the plane's opposite halfspace.
    pub rows: Vec<i32>,
    pub centre: Vec<f64>,
    pub c_law: Vec<f64>,
    pub c_offset: f64,
    pub rho_law: WireMatrix,
    pub rho_offset: Vec<f64>,
    pub w_law: WireMatrix,
    pub w_offset: Vec<f64>,
    /// `κ` by its affine law ([`Region::affine`]).
    pub affine: bool,
}

/// A check the generator ran, as it reported it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WireCheck {
    pub name: String,
    pub ok: bool,
    pub excess: f64,
}

/// The body of a table file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub system: String,
    pub a: WireMatrix,
    pub b: WireMatrix,
    pub k: WireMatrix,
    pub fv: WireMatrix,
    pub fo: WireMatrix,
    pub fu: WireMatrix,
    pub gu: Vec<f64>,
    pub qg: WireMatrix,
    /// The hyperplanes `a'θ ≤ b` of the regions' rows, `n + 1` numbers
    /// each (`a`, then `b`), each once: a facet shared by two regions, or
    /// by several regions along a facet of `Ωv`, is one plane.
    pub planes: Vec<f64>,
    pub regions: Vec<WireRegion>,
    /// Point location over `regions` ([`crate::locate`]), its `planes`
    /// empty on the wire: they are `tree_planes`.
    pub tree: LocateTree,
    /// The tree's hyperplanes as planes of `planes` (`±(index + 1)`, as a
    /// region's rows): they are facets of the regions, stored once.
    pub tree_planes: Vec<i32>,
    /// The generator's checks. (No generation time: a table's bytes are a
    /// function of its system alone, whatever the machine or the number of
    /// threads, so that tables can be compared byte for byte.)
    pub checks: Vec<WireCheck>,
}

/// One region `{θ : H θ ≤ h}` (rows of unit norm) with its laws in
/// `δ = θ − centre`: `c = c_law'δ + c_offset`, `ρ = rho_law δ + rho_offset`,
/// and `w(y) = w_law y + w_offset` at `y = ρ/c` on the face of `Ωv` — what
/// the file stores — and the law they compose, `κ = kappa_law δ +
/// kappa_offset` ([`composed_kappa`], found at loading).
/// Centred because the laws of thin cells have slopes of 1e6: `law·θ +
/// offset` loses `1e6·ε·‖θ‖ ≈ 1e-9` to cancellation, `law·δ` only
/// `1e6·ε·‖δ‖` with `δ` within the region's size.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    pub h: Matrix,
    pub g: Vec<f64>,
    pub centre: Vec<f64>,
    pub c_law: Vec<f64>,
    pub c_offset: f64,
    pub rho_law: Matrix,
    pub rho_offset: Vec<f64>,
    pub w_law: Matrix,
    pub w_offset: Vec<f64>,
    /// `κ`'s slope in `δ` (m × n) and its value at the centre.
    pub kappa_law: Matrix,
    pub kappa_offset: Vec<f64>,
    /// `κ` is evaluated by `kappa_law` (else as the convex combination,
    /// [`Table::eval`]): the generator marks the regions whose laws satisfy
    /// the IBC LP's rows `Fv ρ ≤ c`, `Fo(θ − ρ) ≤ 1 − c` at every vertex (a
    /// maximum of affine functions of `θ`: held at the vertices, held on
    /// the whole region), where the combination's pulls onto `Ωv` and `Ωo`
    /// change nothing and the two forms agree. On thin cells the steep
    /// laws miss those rows by 1e-9 at some vertex, and there only the
    /// pulls keep `κ ∈ U`.
    pub affine: bool,
}

impl Region {
    /// The largest violation of the region's rows at `θ`.
    pub fn violation(&self, theta: &[f64]) -> f64 {
        self.violation_within(theta, f64::INFINITY)
            .unwrap_or(f64::INFINITY)
    }

    /// [`Region::violation`] when it is at most `tol`, else `None` — found
    /// at the first row beyond `tol`, without the rest: point location
    /// only asks which region holds `θ`, and in a leaf the regions that do
    /// not are most of the candidates.
    pub fn violation_within(&self, theta: &[f64], tol: f64) -> Option<f64> {
        let n = self.h.cols();
        unrolled!(n, N => self.violation_fixed::<N>(theta, tol), _ => self.violation_any(theta, tol))
    }

    /// [`Region::violation_within`] for rows of any length.
    fn violation_any(&self, theta: &[f64], tol: f64) -> Option<f64> {
        let rows = self.h.data().chunks_exact(self.h.cols().max(1));
        worst_within(rows.map(|row| dot(row, theta)), &self.g, tol)
    }

    /// [`Region::violation_within`] for rows of `N` entries, each product
    /// unrolled and summed as [`dot`] sums it (the same bits), without a
    /// dispatch on the length at every row: a leaf's candidates are tested
    /// row after row.
    fn violation_fixed<const N: usize>(&self, theta: &[f64], tol: f64) -> Option<f64> {
        let Some(theta) = theta.first_chunk::<N>() else {
            return self.violation_any(theta, tol);
        };
        let rows = self.h.data().chunks_exact(N).map(|row| {
            let mut v = -0.0;
            for j in 0..N {
                v += row[j] * theta[j];
            }
            v
        });
        worst_within(rows, &self.g, tol)
    }

    pub fn c(&self, theta: &[f64]) -> f64 {
        centred_dot(&self.c_law, theta, &self.centre) + self.c_offset
    }
    /// `ρ` at `θ`, into `rho` (length n). No allocation.
    pub fn rho(&self, theta: &[f64], rho: &mut [f64]) {
        for (i, out) in rho.iter_mut().enumerate().take(self.rho_offset.len()) {
            *out = centred_dot(self.rho_law.row(i), theta, &self.centre) + self.rho_offset[i];
        }
    }
    /// `κ` at `θ` by the composed affine law, where `c` (clamped) is `c`,
    /// into `kappa` (length m); `gain` is `K`. Exact at the ends, as the
    /// convex combination is: where `c = 1`, `ρ = θ` and `κ = w(θ)`;
    /// where `c = 0`, `κ = −Kθ`. No allocation.
    pub fn affine_kappa(&self, theta: &[f64], c: f64, gain: &Matrix, kappa: &mut [f64]) {
        for (j, out) in kappa.iter_mut().enumerate().take(self.kappa_offset.len()) {
            *out = affine_kappa_entry(
                (theta, c),
                (self.kappa_law.row(j), self.kappa_offset[j], &self.centre),
                (self.w_law.row(j), self.w_offset[j]),
                gain.row(j),
            );
        }
    }
}

/// Entry `j` of [`Region::affine_kappa`] from row `j` of each law:
/// `(θ, c)`, the composed law's row, offset and centre, `w`'s row and
/// offset, `K`'s row — for the generator too, whose checks evaluate what
/// the runtime does.
pub fn affine_kappa_entry(
    (theta, c): (&[f64], f64),
    (law, offset, centre): (&[f64], f64, &[f64]),
    (w_law, w_offset): (&[f64], f64),
    gain: &[f64],
) -> f64 {
    if c >= 1.0 - C_END {
        in_order_dot(w_law, theta) + w_offset
    } else if c <= C_END {
        -in_order_dot(gain, theta)
    } else {
        centred_dot(law, theta, centre) + offset
    }
}

/// The law a region's `c`, `ρ` and `w` compose, `κ = kappa_law δ +
/// kappa_offset` in `δ = θ − centre`: `κ = c·w(ρ/c) − K(θ − ρ)`
/// (DESIGN.md §1, control (9)) is `(W + K)ρ + w₀c − Kθ`, affine where
/// `c`, `ρ` and `w` are, so its slope is `(W + K)R + w₀c_law' − K` and its
/// value at the centre `(W + K)r₀ + w₀c₀ − K·centre`. One function for
/// the generator, whose checks run on these numbers, and for loading,
/// which computes them again from the file: the same bits. `k` is m × n,
/// `rho_law` n × n, `w_law` m × n, the vectors of matching lengths.
// Index loops mirror the formula (rows j of K and W, coordinates i, l).
#[allow(clippy::needless_range_loop)]
pub fn composed_kappa(
    k: &Matrix,
    centre: &[f64],
    (c_law, c_offset): (&[f64], f64),
    (rho_law, rho_offset): (&Matrix, &[f64]),
    (w_law, w_offset): (&Matrix, &[f64]),
) -> (Matrix, Vec<f64>) {
    let (m, n) = (k.rows(), k.cols());
    let mut slope = Vec::with_capacity(m * n);
    let mut offset = Vec::with_capacity(m);
    for j in 0..m {
        for i in 0..n {
            let mut s = w_offset[j] * c_law[i] - k.get(j, i);
            for l in 0..n {
                s += (w_law.get(j, l) + k.get(j, l)) * rho_law.get(l, i);
            }
            slope.push(s);
        }
        let mut s = w_offset[j] * c_offset;
        for l in 0..n {
            s += (w_law.get(j, l) + k.get(j, l)) * rho_offset[l] - k.get(j, l) * centre[l];
        }
        offset.push(s);
    }
    // m·n entries by construction.
    let slope = Matrix::from_row_major(m, n, slope).unwrap_or_else(|| Matrix::zeros(m, n));
    (slope, offset)
}

/// `Σ aᵢ bᵢ`, summed in order from 0 (as the exported C code's `dot`).
fn in_order_dot(a: &[f64], b: &[f64]) -> f64 {
    let mut s = 0.0;
    for (x, y) in a.iter().zip(b) {
        s += x * y;
    }
    s
}

/// `max_i (products_i − g_i)` when no row exceeds `tol`, else `None`
/// (found at the first such row: in a leaf, the regions that do not hold
/// the point are most of the candidates, and sequential search tests all
/// of them).
fn worst_within(products: impl Iterator<Item = f64>, g: &[f64], tol: f64) -> Option<f64> {
    let mut worst = f64::NEG_INFINITY;
    for (p, &g) in products.zip(g) {
        let v = p - g;
        if v > tol {
            return None;
        }
        // As `f64::max` (a NaN row is skipped), without its NaN test.
        worst = if v > worst { v } else { worst };
    }
    Some(worst)
}

/// `Σ lᵢ (θᵢ − oᵢ)`, summed in order (as the exported C code sums it, so
/// that both give the same bits).
fn centred_dot(law: &[f64], theta: &[f64], centre: &[f64]) -> f64 {
    let mut s = 0.0;
    for ((l, t), o) in law.iter().zip(theta).zip(centre) {
        s += l * (t - o);
    }
    s
}

/// Plane `|id| − 1` of `planes` (`n + 1` numbers each) and the sign of
/// `id` (negative: the opposite halfspace); an error for 0 or an index
/// past the list.
fn plane_of(planes: &[f64], n: usize, id: i32) -> Result<(&[f64], f64), TableError> {
    let index = id.unsigned_abs() as usize;
    if id == 0 || index > planes.len() / (n + 1) {
        return Err(TableError::Inconsistent("a row's plane"));
    }
    let sign = if id < 0 { -1.0 } else { 1.0 };
    Ok((&planes[(index - 1) * (n + 1)..index * (n + 1)], sign))
}

/// A loaded table.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub system: String,
    pub data: ControllerData,
    pub regions: Vec<Region>,
    pub tree: LocateTree,
    pub checks: Vec<WireCheck>,
}

/// `c` at or below this is 0 and at or above `1 − C_END` is 1 (the parts of
/// the convex combination that vanish there are left out, as online).
pub const C_END: f64 = 1e-12;

impl Table {
    /// The first of the generator's checks that failed when the table was
    /// written (`ibt generate` writes such a table, so that it can be
    /// inspected, and exits 1), or `"no check recorded"` for a table that
    /// records none; `None` when every check passed. A table with a failed
    /// check is not certified: the `ibt` commands that run or export a law
    /// refuse it, and so does [`crate::control::Controller::new`].
    pub fn failed_check(&self) -> Option<&str> {
        if self.checks.is_empty() {
            return Some("no check recorded");
        }
        self.checks.iter().find(|c| !c.ok).map(|c| c.name.as_str())
    }

    /// The file's bytes for `body`.
    pub fn encode(body: &Body) -> Result<Vec<u8>, TableError> {
        let payload = postcard::to_allocvec(body).map_err(|_| TableError::Decode)?;
        let n = body.a.rows;
        let m = body.b.cols;
        let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&n.to_le_bytes());
        out.extend_from_slice(&m.to_le_bytes());
        out.extend_from_slice(&(body.regions.len() as u32).to_le_bytes());
        out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
        out.extend_from_slice(&checksum(&payload).to_le_bytes());
        out.extend_from_slice(&payload);
        Ok(out)
    }

    /// Loads and validates a table (module documentation).
    pub fn from_bytes(bytes: &[u8]) -> Result<Table, TableError> {
        if bytes.len() < HEADER_LEN {
            if bytes.len() >= 8 && bytes[..8] != MAGIC {
                return Err(TableError::BadMagic);
            }
            return Err(TableError::Truncated {
                needed: HEADER_LEN,
                found: bytes.len(),
            });
        }
        if bytes[..8] != MAGIC {
            return Err(TableError::BadMagic);
        }
        let u32_at =
            |o: usize| u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let u64_at = |o: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[o..o + 8]);
            u64::from_le_bytes(b)
        };
        let version = u32_at(8);
        if version != FORMAT_VERSION {
            return Err(TableError::Version(version));
        }
        let (n, m, count) = (u32_at(12), u32_at(16), u32_at(20));
        if n == 0 || n > MAX_DIM || m == 0 || m > MAX_DIM || count > MAX_REGIONS {
            return Err(TableError::Inconsistent("header dimensions"));
        }
        let len = u64_at(24);
        let available = (bytes.len() - HEADER_LEN) as u64;
        if len > available {
            return Err(TableError::Truncated {
                needed: HEADER_LEN.saturating_add(len.min(usize::MAX as u64) as usize),
                found: bytes.len(),
            });
        }
        if len < available {
            return Err(TableError::Inconsistent("body length"));
        }
        let payload = &bytes[HEADER_LEN..];
        let computed = checksum(payload);
        let stored = u64_at(32);
        if computed != stored {
            return Err(TableError::Checksum { stored, computed });
        }
        let body: Body = postcard::from_bytes(payload).map_err(|_| TableError::Decode)?;
        Table::from_body(body, n as usize, m as usize, count as usize)
    }

    fn from_body(body: Body, n: usize, m: usize, count: usize) -> Result<Table, TableError> {
        let finite = |v: &[f64], what| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(TableError::NonFinite(what))
            }
        };
        let sized = |v: &[f64], len: usize, what| {
            if v.len() != len {
                return Err(TableError::Inconsistent(what));
            }
            finite(v, what)
        };
        if body.regions.len() != count {
            return Err(TableError::Inconsistent("region count"));
        }
        let data = ControllerData {
            a: body.a.into_matrix("a", Some(n), n)?,
            b: body.b.into_matrix("b", Some(n), m)?,
            k: body.k.into_matrix("k", Some(m), n)?,
            outer: NormalizedPolytope::new(body.fv.into_matrix("fv", None, n)?),
            inner: NormalizedPolytope::new(body.fo.into_matrix("fo", None, n)?),
            fu: body.fu.into_matrix("fu", Some(body.gu.len()), m)?,
            gu: body.gu,
            qg: body.qg.into_matrix("qg", Some(n), n)?,
        };
        data.validate()
            .map_err(|_| TableError::Inconsistent("controller data"))?;
        let mut regions = Vec::with_capacity(body.regions.len());
        finite(&body.planes, "planes")?;
        if !body.planes.len().is_multiple_of(n + 1) {
            return Err(TableError::Inconsistent("plane list"));
        }
        for r in body.regions {
            let rows = r.rows.len();
            // Row i of H and h: ±plane.
            let mut h = Vec::with_capacity(rows * n);
            let mut g = Vec::with_capacity(rows);
            for &id in &r.rows {
                let (plane, sign) = plane_of(&body.planes, n, id)?;
                h.extend(plane[..n].iter().map(|x| sign * x));
                g.push(sign * plane[n]);
            }
            sized(&r.centre, n, "region centre")?;
            sized(&r.c_law, n, "region c law")?;
            finite(&[r.c_offset], "region c offset")?;
            sized(&r.rho_offset, n, "region ρ offset")?;
            sized(&r.w_offset, m, "region w offset")?;
            if rows == 0 {
                return Err(TableError::Inconsistent("region without rows"));
            }
            let rho_law = r.rho_law.into_matrix("region ρ law", Some(n), n)?;
            let w_law = r.w_law.into_matrix("region w law", Some(m), n)?;
            let (kappa_law, kappa_offset) = composed_kappa(
                &data.k,
                &r.centre,
                (&r.c_law, r.c_offset),
                (&rho_law, &r.rho_offset),
                (&w_law, &r.w_offset),
            );
            // Finite parts can compose to an overflow.
            finite(kappa_law.data(), "region κ law")?;
            finite(&kappa_offset, "region κ law")?;
            regions.push(Region {
                h: Matrix::from_row_major(rows, n, h)
                    .ok_or(TableError::Inconsistent("region H"))?,
                g,
                centre: r.centre,
                c_law: r.c_law,
                c_offset: r.c_offset,
                rho_law,
                rho_offset: r.rho_offset,
                w_law,
                w_offset: r.w_offset,
                kappa_law,
                kappa_offset,
                affine: r.affine,
            });
        }
        if !body.tree.planes.is_empty() {
            return Err(TableError::Inconsistent(
                "tree planes outside the plane list",
            ));
        }
        let mut tree = body.tree;
        for &id in &body.tree_planes {
            let (plane, sign) = plane_of(&body.planes, n, id)?;
            tree.planes.extend(plane.iter().map(|x| sign * x));
        }
        tree.validate(n, regions.len())
            .map_err(|e| TableError::Inconsistent(e.0))?;
        Ok(Table {
            system: body.system,
            data,
            regions,
            tree,
            checks: body.checks,
        })
    }

    pub fn n(&self) -> usize {
        self.data.n()
    }
    pub fn m(&self) -> usize {
        self.data.m()
    }

    /// The region holding `θ` (length n): the first of its leaf's regions
    /// that holds it exactly, else the one it violates least, within the
    /// tree's tolerance ([`crate::locate`]) — in at most `tree.depth`
    /// hyperplane tests and `tree.widest_leaf` region tests. Not merely the
    /// first within the tolerance: neighbouring laws differ by their slope
    /// times the distance, and the thin cells' slopes of 1e6 would turn a
    /// point 1e-9 outside a region into 1e-3 of error in `c`. If none of
    /// the leaf's regions is within the tolerance (possible only within
    /// twice the tree's margin of a split nearly tangent to `∂Ωv`),
    /// sequential search by the same rule, so that a point of a region is
    /// never lost. `None` for a point in no region, or of the wrong length.
    /// No allocation.
    pub fn locate(&self, theta: &[f64]) -> Option<usize> {
        self.locate_in_leaf(theta)
            .or_else(|| self.locate_sequential(theta, self.tree.tolerance))
    }

    /// [`Table::locate`] without its sequential fallback.
    pub fn locate_in_leaf(&self, theta: &[f64]) -> Option<usize> {
        if theta.len() != self.n() {
            return None;
        }
        self.nearest(
            self.tree.leaf(theta).iter().map(|&k| k as usize),
            theta,
            self.tree.tolerance,
        )
    }

    /// The region holding `θ` by [`Table::locate`]'s rule, `tol` for the
    /// tolerance (rows of unit norm), by sequential search: the obviously
    /// correct point location.
    pub fn locate_sequential(&self, theta: &[f64], tol: f64) -> Option<usize> {
        if theta.len() != self.n() {
            return None;
        }
        self.nearest(0..self.regions.len(), theta, tol)
    }

    /// Of `candidates`, the first region holding `θ` exactly, else the one
    /// violated least if within `tol`.
    fn nearest(
        &self,
        candidates: impl Iterator<Item = usize>,
        theta: &[f64],
        tol: f64,
    ) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for k in candidates {
            let Some(v) = self.regions[k].violation_within(theta, tol) else {
                continue;
            };
            if v <= 0.0 {
                return Some(k);
            }
            if v <= tol && best.is_none_or(|(_, b)| v < b) {
                best = Some((k, v));
            }
        }
        best.map(|(k, _)| k)
    }

    /// `c` and `κ` on region `k` at `θ`, into `kappa` (length m), with
    /// `scratch` of length 2n: on a region marked [`Region::affine`], its
    /// composed law ([`Region::affine_kappa`]); elsewhere the convex combination
    /// `c·w(θv) + (1 − c)(−K θo)`, `θv = ρ/c` pulled back onto `Ωv` and
    /// `θo = (θ − ρ)/(1 − c)` onto `Ωo` — `κ ∈ U` whatever the round-off of
    /// the stored laws (which are steep on thin cells) — and `ρ` exact at
    /// the ends, as online: `θ` where `c = 1`, 0 where `c = 0`. No
    /// allocation.
    // Index loops mirror the formulas (rows j of K and W, coordinates i).
    #[allow(clippy::needless_range_loop)]
    pub fn eval(&self, k: usize, theta: &[f64], kappa: &mut [f64], scratch: &mut [f64]) -> f64 {
        let (n, m) = (self.n(), self.m());
        let r = &self.regions[k];
        let c = r.c(theta).clamp(0.0, 1.0);
        if r.affine {
            r.affine_kappa(theta, c, &self.data.k, kappa);
            return c;
        }
        let (rho, part) = scratch.split_at_mut(n);
        if c >= 1.0 - C_END {
            rho[..n].copy_from_slice(&theta[..n]);
        } else if c <= C_END {
            rho[..n].fill(0.0);
        } else {
            r.rho(theta, rho);
        }
        kappa[..m].fill(0.0);
        if c < 1.0 - C_END {
            for i in 0..n {
                part[i] = (theta[i] - rho[i]) / (1.0 - c);
            }
            let g = self.data.inner.gauge(&part[..n]).max(1.0);
            for j in 0..m {
                kappa[j] -= dot(self.data.k.row(j), &part[..n]) / g * (1.0 - c);
            }
        }
        if c > C_END {
            for i in 0..n {
                part[i] = rho[i] / c;
            }
            let g = self.data.outer.gauge(&part[..n]).max(1.0);
            for j in 0..m {
                kappa[j] += (dot(r.w_law.row(j), &part[..n]) / g + r.w_offset[j]) * c;
            }
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    /// A region's violation by the unrolled rows (`n ≤ 8`) is the plain
    /// one bit for bit, within the tolerance or not, in every dimension
    /// they cover and beyond (pseudo-random rows and points).
    #[test]
    fn unrolled_violation_is_the_plain_one() {
        let mut next = crate::test_sequence(0x2545_f491_4f6c_dd1d);
        for n in 1..=10 {
            for trial in 0..300 {
                let rows = 1 + trial % 7;
                let h = Matrix::from_row_major(rows, n, (0..rows * n).map(|_| next()).collect())
                    .unwrap();
                let region = Region {
                    g: (0..rows).map(|_| next()).collect(),
                    h,
                    centre: vec![0.0; n],
                    c_law: vec![0.0; n],
                    c_offset: 0.0,
                    rho_law: Matrix::zeros(n, n),
                    rho_offset: vec![0.0; n],
                    w_law: Matrix::zeros(1, n),
                    w_offset: vec![0.0],
                    kappa_law: Matrix::zeros(1, n),
                    kappa_offset: vec![0.0],
                    affine: false,
                };
                let theta: Vec<f64> = (0..n).map(|_| next()).collect();
                let tol = [0.0, 0.3, f64::INFINITY][trial % 3];
                let plain = region
                    .h
                    .data()
                    .chunks_exact(n)
                    .zip(&region.g)
                    .map(|(row, g)| dot(row, &theta) - g)
                    .try_fold(f64::NEG_INFINITY, |w, v| (v <= tol).then_some(w.max(v)));
                assert_eq!(
                    region.violation_within(&theta, tol).map(f64::to_bits),
                    plain.map(f64::to_bits),
                    "n = {n}, trial {trial}"
                );
            }
        }
    }
}
