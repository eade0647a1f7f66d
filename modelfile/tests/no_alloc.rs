//! After construction a SAC step on a model file's model allocates nothing
//! either, on the tape and on the JIT: every re-expressed built-in and every
//! example. (The tape's register file is per thread and grows on the first
//! evaluation only, which the first steps cover.)

#![allow(unsafe_code)] // A counting global allocator needs unsafe; nothing else here does.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use sac_core::{DynOutcome, ScheduleOf};
use sac_modelfile::eval::Backend;
use sac_models::Origin;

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
fn file_model_steps_do_not_allocate() {
    TRACKING.with(|t| t.set(true));
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(ALLOCATIONS.load(Ordering::Relaxed) > before);
    drop(v);
    TRACKING.with(|t| t.set(false));
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../examples/models");
    let mut texts: Vec<(String, String)> = sac_modelfile::BUILTIN_FILES
        .iter()
        .map(|(n, t)| (n.to_string(), t.to_string()))
        .collect();
    for f in std::fs::read_dir(dir).unwrap() {
        let p = f.unwrap().path();
        texts.push((p.display().to_string(), std::fs::read_to_string(&p).unwrap()));
    }
    let mut backends = vec![Backend::Tape];
    if sac_modelfile::eval::JIT_AVAILABLE {
        // Tiered: the native code lands part-way (on another thread, whose
        // allocations are not counted): the steps across the switch too.
        backends.extend([Backend::Jit, Backend::Tiered]);
    }
    for backend in backends {
        for (name, text) in &texts {
            let entry = sac_modelfile::load_with(text, Origin::Inline, backend).unwrap();
            for p in entry.presets() {
                let mut ctl = entry.controller(&p).unwrap();
                let mut plant = entry.plant(&p, &Default::default()).unwrap();
                let mut out = DynOutcome::default();
                let mut x = vec![0.0; plant.state_dim()];
                let ts = p.sac.sample_time;
                let n = ((1.0 / ts) as usize).clamp(10, 200);
                for k in 0..n {
                    let track = k >= 3;
                    x.copy_from_slice(plant.state());
                    TRACKING.with(|t| t.set(track));
                    let before = ALLOCATIONS.load(Ordering::Relaxed);
                    let r = ctl.step(k as f64 * ts, &x, plant.location(), &mut out);
                    let after = ALLOCATIONS.load(Ordering::Relaxed);
                    TRACKING.with(|t| t.set(false));
                    r.unwrap_or_else(|e| panic!("{name}/{}: {e}", p.name));
                    if track {
                        assert_eq!(after, before, "{name}/{} ({backend:?}): step {k} allocated", p.name);
                    }
                    plant.advance((k + 1) as f64 * ts, &ScheduleOf(&*ctl)).unwrap();
                }
            }
        }
    }
}
