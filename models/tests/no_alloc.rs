//! After construction a SAC step allocates nothing: every model, smooth or with
//! a terminal controller, through the typed and the type-erased interface.

#![allow(unsafe_code)] // A counting global allocator needs unsafe; nothing else here does.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use sac_core::{DynOutcome, ScheduleOf};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static TRACKING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if TRACKING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if TRACKING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steps_do_not_allocate() {
    // The counter itself must see an allocation, or the test proves nothing.
    TRACKING.with(|t| t.set(true));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(ALLOCATIONS.load(Ordering::Relaxed) > before);
    drop(v);
    TRACKING.with(|t| t.set(false));
    for (model, preset) in [
        ("cart-pendulum", "paper-10hz"),
        ("cart-pendulum-reduced", "paper-1khz"),
        ("cart-pendulum-reduced", "paper-ic"),
        ("pendubot", "paper"),
        ("acrobot", "paper"),
        ("diff-drive", "circle"),
        ("bouncing-ball", "paper-up"),
        ("bouncing-ball", "paper-down"),
        ("slip", "stairs"),
        ("walker", "walk"),
        ("walker", "paper"),
    ] {
        let (entry, p) = sac_models::resolve(model, Some(preset), &[]).unwrap();
        let mut ctl = entry.controller(&p).unwrap();
        let mut plant = entry.plant(&p, &Default::default()).unwrap();
        let mut out = DynOutcome::default();
        let mut x = vec![0.0; plant.state_dim()];
        let ts = p.sac.sample_time;
        let n = (4.0 / ts) as usize;
        let mut counted = 0;
        for k in 0..n {
            // The first steps size the reusable buffers (outcome vectors, plant
            // nodes); from then on nothing may allocate.
            let track = k >= 3;
            x.copy_from_slice(plant.state());
            TRACKING.with(|t| t.set(track));
            let before = ALLOCATIONS.load(Ordering::Relaxed);
            // Every third step through step_until with a deadline that is asked
            // but never passes, every fifth one interrupted: neither allocates.
            let calls = Cell::new(0usize);
            let deadline = || {
                calls.set(calls.get() + 1);
                k % 5 == 4 && calls.get() > 40
            };
            if k % 3 == 0 && k % 5 != 4 {
                ctl.step(k as f64 * ts, &x, plant.location(), &mut out).unwrap();
            } else {
                ctl.step_until(k as f64 * ts, &x, plant.location(), &mut out, &deadline)
                    .unwrap();
            }
            let after = ALLOCATIONS.load(Ordering::Relaxed);
            TRACKING.with(|t| t.set(false));
            if track {
                counted += 1;
                assert_eq!(after, before, "{model}/{preset}: step {k} allocated ({:?})", out.status);
            }
            plant.advance((k + 1) as f64 * ts, &ScheduleOf(&*ctl)).unwrap();
        }
        assert!(counted > 30);
    }
}
