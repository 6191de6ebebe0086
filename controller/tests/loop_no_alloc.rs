//! The control loop neither allocates nor frees per cycle: thousands of cycles of cutting, a
//! pause and resume, a protective stop and its reset, jog, and a new registration accepted
//! mid-cut (its trajectory swapped in, the old one handed back while the recycling channel is
//! full), and the quit's shutdown (a category 1 stop, the drives off), counted by a global
//! allocator that counts frees too.

mod rig;

use controller::app::{Controller, Io, LoopHooks, LoopLimits, StepReport, plan_bone, run_loop};
use controller::kinematics::Puma560;
use controller::modes::{JogMode, Mode, OperatorCommand as Op};
use controller::registration_intake::FixedRegistrations;
use controller::rt::StepClock;
use controller::rt::alloc::{AllocCounts, CountingAllocator, count_this_thread, counts};
use wire::{Bone, RegistrationMsg};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

/// Drives the controller through its modes without allocating in the hook itself.
struct Tour {
    step: u32,
    at: u64,
    /// The new registration, published mid-cut.
    moved: RegistrationMsg,
}

/// The step the tour ends on.
const TOUR_END: u32 = 11;

impl<R, F> LoopHooks<R, F, FixedRegistrations> for Tour {
    fn before_cycle(
        &mut self,
        _ctl: &mut Controller,
        _io: &mut Io<'_, R, F, FixedRegistrations>,
        _now: u64,
    ) -> bool {
        // The loop's set-up (its histograms) is done: count from the first cycle on.
        count_this_thread(true);
        true
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        io: &mut Io<'_, R, F, FixedRegistrations>,
        r: &StepReport,
        now: u64,
    ) -> bool {
        let since = now - self.at;
        // Each step: the command for this mode, and whether it was taken.
        let taken = match (self.step, r.mode) {
            (0, Mode::Executing) if since > 3_000_000_000 => ctl.command(now, Op::Pause).taken,
            (1, Mode::Paused) if since > 1_000_000_000 => ctl.command(now, Op::Resume).taken,
            (2, Mode::Executing) if since > 2_000_000_000 => {
                ctl.command(now, Op::EnableReleased).taken
            }
            (3, Mode::ProtectiveStop) if since > 1_000_000_000 => {
                ctl.command(now, Op::EnableHeld);
                ctl.command(now, Op::Reset).taken
            }
            (4, Mode::Paused) => ctl.command(now, Op::JogOn(JogMode::InPlane)).taken,
            (5, Mode::Jog) if since > 1_000_000_000 => ctl.command(now, Op::JogOff).taken,
            (6, Mode::Paused) => ctl.command(now, Op::Resume).taken,
            // The registration process publishes a new result mid-cut.
            (7, Mode::Executing) if since > 1_000_000_000 => {
                io.registrations.publish(Bone::Tibia, self.moved);
                true
            }
            (8, Mode::Paused) => ctl.awaiting_acceptance().is_some(),
            // Acceptance swaps the new trajectory in: the old one is handed back.
            (9, Mode::Paused) => ctl.command(now, Op::AcceptRegistration).taken,
            (10, Mode::Paused) => ctl.command(now, Op::Resume).taken,
            (TOUR_END, _) => false,
            _ => false,
        };
        if taken {
            self.step += 1;
            self.at = now;
        }
        true
    }
}

/// Runs until `until` says so (or `max_cycles`), counting the loop thread's heap calls.
struct Until<P>(P);

impl<R, F, S, P: FnMut(&Controller) -> bool> LoopHooks<R, F, S> for Until<P> {
    fn before_cycle(&mut self, _: &mut Controller, _: &mut Io<'_, R, F, S>, _: u64) -> bool {
        count_this_thread(true);
        true
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        _: &mut Io<'_, R, F, S>,
        _: &StepReport,
        _: u64,
    ) -> bool {
        !(self.0)(ctl)
    }
}

/// One test in this binary: the counters are global, so a second test on another thread
/// would count into this one's figures.
#[test]
fn no_allocation_and_no_free_per_cycle() {
    // The counter sees frees: a box made before counting and dropped while counting is one.
    let boxed = Box::new([7u8; 64]);
    std::hint::black_box(&boxed);
    let before = counts();
    count_this_thread(true);
    drop(boxed);
    count_this_thread(false);
    let d = counts().since(&before);
    assert_eq!((d.frees, d.bytes_freed, d.allocations), (1, 64, 0), "{d:?}");

    // A rendezvous channel: nobody waits on it, so every hand-back finds it full.
    let mut rig = rig::rig_with_recycling(&["tibia.toml"], 0);
    let pose = rig.plans[0].plan.default_robot_from_ct;
    let moved = nalgebra::Isometry3::translation(0.0005, 0.0, 0.0) * pose;
    // Planned off the loop, as the planner thread does; it waits in the loop's inbox.
    let moved_msg = rig::registration(&rig.plans[0], moved, 2);
    let moved_id = rig::id_of(&moved_msg);
    let replanned = plan_bone(&rig.plans[0], &Puma560::corke(), &moved, moved_id).unwrap();
    let mut clock = StepClock::new(1_000_000_000);
    let mut io = Io {
        robot: &mut rig.arm,
        ft: &mut rig.ft,
        registrations: &mut rig.regs,
        bone_monitor: &mut controller::hw::NoBoneMonitor,
    };
    // Boot and start (allocation allowed: set-up).
    struct Start;
    impl<R, F, S> LoopHooks<R, F, S> for Start {
        fn after_cycle(
            &mut self,
            ctl: &mut Controller,
            _io: &mut Io<'_, R, F, S>,
            r: &StepReport,
            now: u64,
        ) -> bool {
            if matches!(r.mode, Mode::Idle | Mode::Ready) && ctl.awaiting_power_on() {
                ctl.command(now, Op::PowerOn);
            }
            if r.mode == Mode::Ready {
                ctl.command(now, Op::EnableHeld);
                ctl.command(now, Op::Start);
            }
            r.mode != Mode::Executing
        }
    }
    run_loop(
        &mut rig.ctl,
        &mut clock,
        &mut io,
        LoopLimits {
            max_cycles: Some(10_000),
            ..Default::default()
        },
        &mut Start,
    );
    assert_eq!(rig.ctl.mode(), Mode::Executing);
    let first_id = rig.ctl.intake().in_use(Bone::Tibia).map(|r| r.id);
    assert!(first_id.is_some());
    rig.planned.send(Box::new(replanned)).unwrap();

    let before = counts();
    let mut tour = Tour {
        step: 0,
        at: clock_now(&clock),
        moved: moved_msg,
    };
    let report = run_loop(
        &mut rig.ctl,
        &mut clock,
        &mut io,
        LoopLimits {
            max_cycles: Some(20_000),
            ..Default::default()
        },
        &mut tour,
    );
    count_this_thread(false);
    let counted = counts().since(&before);
    assert_eq!(tour.step, TOUR_END, "the tour reached every mode");
    assert_eq!(rig.ctl.intake().in_use(Bone::Tibia).unwrap().id, moved_id);
    assert!(report.stats.cycles >= 20_000);
    assert_eq!(
        counted,
        AllocCounts::default(),
        "heap calls on the loop thread in {} cycles",
        report.stats.cycles
    );
    // The replaced trajectory waits for the channel instead of being freed on the loop.
    assert_eq!(rig.ctl.recycling().waiting(), 1);
    assert_eq!(rig.ctl.recycling().leaked(), 0);

    // Once the planner's end takes it, it leaves through the channel, still without a free.
    let recycled = rig.recycled.clone();
    let taker = std::thread::spawn(move || {
        recycled
            .recv_timeout(std::time::Duration::from_secs(20))
            .map(|p| Some(p.registration_id))
    });
    let before = counts();
    // Kept until counting is off: dropping the report frees its histograms.
    let _report = run_loop(
        &mut rig.ctl,
        &mut clock,
        &mut io,
        LoopLimits {
            max_cycles: Some(5_000_000),
            ..Default::default()
        },
        &mut Until(|ctl: &Controller| ctl.recycling().waiting() == 0),
    );
    count_this_thread(false);
    let counted = counts().since(&before);
    assert_eq!(
        taker.join().unwrap(),
        Ok(first_id),
        "the first registration's trajectory came back"
    );
    assert_eq!(counted.frees, 0, "{counted:?}");
    assert_eq!(
        counted.allocations + counted.reallocations,
        0,
        "{counted:?}"
    );

    // The quit ends the run through a category 1 stop with the drives off, still without a
    // heap call.
    let before = counts();
    let mut quit = Quit(false);
    let report = run_loop(
        &mut rig.ctl,
        &mut clock,
        &mut io,
        LoopLimits {
            max_cycles: Some(10_000),
            ..Default::default()
        },
        &mut quit,
    );
    count_this_thread(false);
    let counted = counts().since(&before);
    assert_eq!(report.end, controller::app::runner::EndReason::Quit);
    assert!(rig.ctl.shutdown_report().is_some_and(|s| s.confirmed_off));
    assert_eq!(counted, AllocCounts::default(), "{counted:?}");
}

/// Asks to quit in its first cycle, counting the loop thread's heap calls.
struct Quit(bool);

impl<R, F, S> LoopHooks<R, F, S> for Quit {
    fn before_cycle(&mut self, _: &mut Controller, _: &mut Io<'_, R, F, S>, _: u64) -> bool {
        count_this_thread(true);
        true
    }

    fn after_cycle(
        &mut self,
        ctl: &mut Controller,
        _: &mut Io<'_, R, F, S>,
        _: &StepReport,
        now: u64,
    ) -> bool {
        if !self.0 {
            self.0 = ctl.command(now, Op::Quit).taken;
        }
        true
    }
}

fn clock_now(c: &StepClock) -> u64 {
    use controller::hw::Clock;
    c.now_ns()
}
