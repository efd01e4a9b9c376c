use ibt::lp::Lp;
use nalgebra::{DMatrix, DVector};
fn main() {
    let d: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("/tmp/badlp.json").unwrap()).unwrap();
    let rows = d["rows"].as_u64().unwrap() as usize;
    let cols = d["cols"].as_u64().unwrap() as usize;
    let a: Vec<f64> = serde_json::from_value(d["a"].clone()).unwrap();
    let b: Vec<f64> = serde_json::from_value(d["b"].clone()).unwrap();
    let c: Vec<f64> = serde_json::from_value(d["c"].clone()).unwrap();
    let am = DMatrix::from_row_slice(rows, cols, &a);
    let lp = Lp::inequalities(DVector::from_vec(c), am, DVector::from_vec(b));
    let t = std::time::Instant::now();
    let s = lp.solve();
    println!(
        "{:?} {:?}",
        s.as_ref().map(|s| (s.status, s.objective)),
        t.elapsed()
    );
}
