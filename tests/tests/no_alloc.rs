//! The runtime allocates nothing once loaded (issue 10 item 4): point
//! location (tree and sequential) and `κ` evaluation on points all over
//! `Ωv`, and whole control steps in closed loop, under a counting global
//! allocator.

use ibt_tests::{point_in_outer, shipped_table, Rng};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts the allocations made on the thread that switched counting on.
struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            COUNT.with(|c| c.set(c.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// The allocations `f` makes on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(0));
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    COUNT.with(|c| c.get())
}

#[test]
fn the_explicit_law_allocates_nothing() {
    // The counter must see an allocation, or a zero proves nothing.
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 16]))), 1);
    for name in ["double_integrator", "two_input", "triple_integrator"] {
        let (_, d, t) = shipped_table(name);
        let mut rng = Rng::new(3);
        let points: Vec<Vec<f64>> = (0..2000)
            .map(|_| {
                let g = rng.uniform();
                point_in_outer(&mut rng, &d, g).as_slice().to_vec()
            })
            .collect();
        let (mut kappa, mut scratch) = (vec![0.0; t.m()], vec![0.0; 2 * t.n()]);
        let mut located = 0;
        let count = allocations(|| {
            for p in &points {
                if let Some(k) = t.locate(p) {
                    located += 1;
                    std::hint::black_box(t.eval(k, p, &mut kappa, &mut scratch));
                }
                std::hint::black_box(t.locate_sequential(p, t.tree.tolerance));
            }
        });
        assert_eq!(located, points.len(), "{name}: every point of Ωv located");
        assert_eq!(count, 0, "{name}: {count} allocations in 2000 evaluations");
    }
}

#[test]
fn the_control_step_allocates_nothing() {
    use ibt_runtime::control::{Controller, Mode, Prefilter, Settings};
    let governors = [
        (Mode::Standard, 0.0, Prefilter::None),
        (Mode::Extended, 0.0, Prefilter::None),
        (Mode::Extended, 1.0, Prefilter::None),
        (Mode::Standard, 0.0, Prefilter::SteadyState),
        (Mode::Extended, 1.0, Prefilter::SteadyState),
    ];
    for (name, (mode, smoothing, prefilter)) in
        ["double_integrator", "two_input", "triple_integrator"]
            .into_iter()
            .flat_map(|n| governors.map(|g| (n, g)))
    {
        let (_, d, t) = shipped_table(name);
        let (n, m) = (t.n(), t.m());
        let settings = Settings {
            mode,
            smoothing,
            prefilter,
            ..Settings::default()
        };
        let mut ctl = Controller::new(&t, settings, &vec![0.0; n]).expect("controller");
        // From near a vertex of Ωv toward a reference outside X and back.
        let mut x: Vec<f64> = d.outer_vertices.vertices[0]
            .iter()
            .map(|v| 0.9 * v)
            .collect();
        let references: Vec<Vec<f64>> = (0..200)
            .map(|k| {
                (0..n)
                    .map(|i| {
                        if (k / 50) % 2 == 0 {
                            3.0 * (i + 1) as f64
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        let (mut next, mut steps, mut regulated) = (vec![0.0; n], 0, 0);
        let (mut alone, mut apart) = (vec![0.0; m], 0.0f64);
        let a = t.data.a.clone();
        let b = t.data.b.clone();
        let count = allocations(|| {
            for r in &references {
                // The governor alone (what `ibt bench` times) leaves the
                // state as it was and selects the step's ũ.
                alone.copy_from_slice(ctl.governor_input(&x, r).expect("governor"));
                let s = ctl.step(&x, r).expect("step");
                for (a, b) in alone.iter().zip(s.ut) {
                    apart = apart.max((a - b).abs());
                }
                regulated += usize::from(s.region.is_some());
                for (i, next) in next.iter_mut().enumerate() {
                    *next = (0..n).map(|j| a.get(i, j) * x[j]).sum::<f64>()
                        + (0..m).map(|j| b.get(i, j) * s.u[j]).sum::<f64>();
                }
                x.copy_from_slice(&next);
                steps += 1;
            }
        });
        assert_eq!(steps, references.len());
        assert!(regulated > 0, "{name} {mode:?}: the law was used");
        let gu = t.data.gu.iter().fold(0.0f64, |s, g| s.max(g.abs()));
        // To the extended governor's accuracy: its proximal stages stop
        // within PROX_STALL of their fixed point, and the second call
        // starts from the first one's active set (7.5e-12 seen on the
        // triple integrator; 0 for the standard governor).
        assert!(
            apart <= 1e-10 * gu,
            "{name} {mode:?}: the governor alone and the step differ by {apart:.1e}"
        );
        assert_eq!(
            count, 0,
            "{name} {mode:?}: {count} allocations in {steps} steps"
        );
    }
}
