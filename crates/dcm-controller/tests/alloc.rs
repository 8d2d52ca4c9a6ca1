//! Allocation in the hard loop, measured with a counting global allocator.
//!
//! Counting is per thread (a thread-local switch), so only the tick under test is counted.
//! Every counted allocation is attributed by a backtrace: "inside the QP" when a frame of
//! `dcm_core::qp::` (`solve`, a backend's `solve_once`, which build the solver's matrices;
//! the files under `dcm-core/src/qp/`) is on the stack, "outside" otherwise. The claim: after
//! warm-up, a tick allocates only inside the QP solver — the stop path allocates nothing at
//! all — for the pure core; the whole IPC tick (poll, core, publish, log events) adds exactly
//! one small allocation per published message, inside iceoryx2 0.10's
//! `Publisher::loan_uninit` (an `Rc` of the sample's shared state; not avoidable through its
//! API).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use common::*;
use dcm_controller::logger::spawn_logger;
use dcm_controller::model::ModelSlot;
use dcm_controller::readings::ReadingTable;
use dcm_controller::{Controller, Method, Tick, TickInput, TickOutput};
use dcm_msgs::{
    CommandMode, MAX_GP_POINTS, Message, ModelSnapshot, RobotStates, RssiBatch, monotonic_ns,
};

struct Counting;

thread_local! {
    static TRACK: Cell<bool> = const { Cell::new(false) };
    static IN_HOOK: Cell<bool> = const { Cell::new(false) };
}

static INSIDE_QP: AtomicU64 = AtomicU64::new(0);
static INSIDE_LOAN: AtomicU64 = AtomicU64::new(0);
static OUTSIDE: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);
static FIRST_OUTSIDE: Mutex<Option<String>> = Mutex::new(None);

fn note(size: usize) {
    if !TRACK.with(Cell::get) || IN_HOOK.with(Cell::get) {
        return;
    }
    IN_HOOK.with(|h| h.set(true));
    BYTES.fetch_add(size as u64, Ordering::Relaxed);
    let bt = std::backtrace::Backtrace::force_capture().to_string();
    // Frames are matched by path or by source file: with line tables only, an inlined
    // frame carries its bare name (`solve_once`) and its file, not its module path.
    if bt.contains("dcm_core::qp::") || bt.contains("dcm-core/src/qp/") {
        INSIDE_QP.fetch_add(1, Ordering::Relaxed);
    } else if bt.contains("loan_uninit")
        && (bt.contains("iceoryx2::port::publisher::Publisher") || bt.contains("port/publisher.rs"))
    {
        INSIDE_LOAN.fetch_add(1, Ordering::Relaxed);
    } else {
        OUTSIDE.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut f) = FIRST_OUTSIDE.lock()
            && f.is_none()
        {
            *f = Some(bt);
        }
    }
    IN_HOOK.with(|h| h.set(false));
}

// SAFETY: every call is forwarded to the system allocator unchanged; `note` only touches
// const-initialised thread locals, atomics and (re-entrantly guarded) std code.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note(l.size());
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note(l.size());
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        note(new);
        unsafe { System.realloc(p, l, new) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations (inside the QP, outside, bytes) made by `f` on this thread; the ones inside
/// iceoryx2's `Publisher::loan_uninit` are in [`INSIDE_LOAN`].
fn count<R>(f: impl FnOnce() -> R) -> (u64, u64, u64, R) {
    INSIDE_QP.store(0, Ordering::Relaxed);
    INSIDE_LOAN.store(0, Ordering::Relaxed);
    OUTSIDE.store(0, Ordering::Relaxed);
    BYTES.store(0, Ordering::Relaxed);
    if let Ok(mut f) = FIRST_OUTSIDE.lock() {
        *f = None;
    }
    TRACK.with(|t| t.set(true));
    let r = f();
    TRACK.with(|t| t.set(false));
    (
        INSIDE_QP.load(Ordering::Relaxed),
        OUTSIDE.load(Ordering::Relaxed),
        BYTES.load(Ordering::Relaxed),
        r,
    )
}

fn first_outside() -> String {
    FIRST_OUTSIDE
        .lock()
        .ok()
        .and_then(|f| f.clone())
        .unwrap_or_default()
}

/// One test function: the counters are process-global, so the measurements run in sequence.
#[test]
fn steady_state_ticks_allocate_only_inside_the_qp() {
    core_tick();
    ipc_tick();
}

fn core_tick() {
    let now0 = 80_000_000_000u64;
    for s in [setup(Method::Dcm), setup_mccst(1.2, 1e-3)] {
        let mut gp = trained_gp();
        let mut slot = ModelSlot::<Box<ModelSnapshot>>::new(EPS, MAX_GP_POINTS);
        slot.offer(snapshot_of(&mut gp, 1, now0));
        let mut readings = ReadingTable::new(&s.ids);
        let mut tick = Tick::new(&s);
        let mut out = TickOutput::new(&s.ids);
        let mut run = |k: u64, tick: &mut Tick, out: &mut TickOutput, fresh: bool| {
            let now = now0 + k * 50_000_000;
            let stamp = if fresh { now } else { now0 };
            readings.ingest(&readings_at(stamp), now, 100_000_000);
            let st = states(stamp);
            let input = TickInput {
                now_ns: now,
                started: Instant::now(),
                states: Some(&st),
                model: slot.view(),
                readings: &readings,
                goals: &s.goals,
            };
            // Only the tick itself is counted (building the test's inputs is not).
            let (inside, outside, bytes, ()) = count(|| tick.run(&input, out));
            (inside, outside, bytes)
        };
        for k in 0..5 {
            run(k, &mut tick, &mut out, true);
        }
        let mut total = (0, 0, 0);
        let ticks = 5;
        for k in 5..5 + ticks {
            let (i, o, b) = run(k, &mut tick, &mut out, true);
            assert_eq!(out.mode, CommandMode::Normal);
            total = (total.0 + i, total.1 + o, total.2 + b);
        }
        println!(
            "core tick ({}): {:.1} allocations per tick inside the QP ({:.0} bytes), {} outside",
            s.spec.method.name(),
            total.0 as f64 / ticks as f64,
            total.2 as f64 / ticks as f64,
            total.1
        );
        assert_eq!(
            total.1,
            0,
            "allocation outside the QP:\n{}",
            first_outside()
        );
        assert!(total.0 > 0, "the QP solver does allocate (clarabel setup)");
        // The stop path (stale states) runs no QP and allocates nothing.
        let (i, o, _) = run(100, &mut tick, &mut out, false);
        assert_eq!(out.mode, CommandMode::FallbackStop);
        assert_eq!((i, o), (0, 0), "{}", first_outside());
    }
}

fn readings_at(stamp: u64) -> Vec<dcm_msgs::RssiSample> {
    readings(stamp)
}

fn ipc_tick() {
    // Debug logging on, into a sink: the loop's per-tick log events are exercised too.
    let _ = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::DEBUG)
        .with_writer(std::io::sink)
        .try_init();
    let prefix = dcm_msgs::services::unique_prefix("ctl-alloc");
    let s = setup(Method::Dcm);
    let (log, log_thread) = spawn_logger().unwrap();
    let mut ctl = Controller::new(&s, &prefix, log, None).unwrap();
    let node = dcm_msgs::ports::DcmNode::new("alloc-test", &prefix).unwrap();
    let mut states_out = node.outbox::<RobotStates>().unwrap();
    let mut model_out = node.outbox::<ModelSnapshot>().unwrap();
    let mut rssi_out = node.outbox::<RssiBatch>().unwrap();
    let mut commands_in = node.latest::<dcm_msgs::WheelCommands>().unwrap();
    let mut gp = trained_gp();
    model_out
        .publish_in_place(|m| {
            fill_snapshot(m, &mut gp);
            Ok(())
        })
        .unwrap();
    let publish_inputs =
        |states_out: &mut dcm_msgs::ports::Outbox<RobotStates>,
         rssi_out: &mut dcm_msgs::ports::Outbox<RssiBatch>| {
            let now = monotonic_ns();
            states_out
                .publish_in_place(|m| {
                    for r in states(now) {
                        m.push(r)?;
                    }
                    Ok(())
                })
                .unwrap();
            rssi_out
                .publish_in_place(|m| {
                    for r in readings(now) {
                        m.push(r)?;
                    }
                    Ok(())
                })
                .unwrap();
        };
    for _ in 0..10 {
        publish_inputs(&mut states_out, &mut rssi_out);
        ctl.tick_once();
    }
    assert_eq!(ctl.model_seq(), Some(1));
    let ticks = 10;
    let mut total = (0, 0, 0);
    let mut loans = 0;
    let mut times = vec![];
    for _ in 0..ticks {
        publish_inputs(&mut states_out, &mut rssi_out);
        let (i, o, b, mode) = count(|| ctl.tick_once().mode);
        assert_eq!(mode, CommandMode::Normal);
        total = (total.0 + i, total.1 + o, total.2 + b);
        loans += INSIDE_LOAN.load(Ordering::Relaxed);
        times.push(ctl.times());
    }
    commands_in.poll().unwrap();
    let got = commands_in.get().unwrap();
    assert_eq!(got.mode(), Ok(CommandMode::Normal));
    assert_eq!(got.validate(), Ok(()));
    println!(
        "IPC tick (poll + core + publish + log): {:.1} allocations per tick inside the QP, {:.1} inside iceoryx2's Publisher::loan_uninit ({:.0} bytes in all), {} elsewhere; last tick {:?}",
        total.0 as f64 / ticks as f64,
        loans as f64 / ticks as f64,
        total.2 as f64 / ticks as f64,
        total.1,
        times.last()
    );
    assert_eq!(
        total.1,
        0,
        "allocation outside the QP:\n{}",
        first_outside()
    );
    // iceoryx2 0.10 allocates one small Rc per loan: one for the commands, one for the
    // status. Nothing else.
    assert_eq!(loans, 2 * ticks);
    // Stop path over IPC: states stop arriving and age out.
    std::thread::sleep(std::time::Duration::from_millis(250));
    let (i, o, _, mode) = count(|| ctl.tick_once().mode);
    assert_eq!(mode, CommandMode::FallbackStop);
    assert_eq!((i, o), (0, 0), "{}", first_outside());
    assert_eq!(INSIDE_LOAN.load(Ordering::Relaxed), 2);
    drop(ctl);
    log_thread.join().unwrap();
}
