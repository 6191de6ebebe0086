//! The machine's wake-up latency floor: the loop's own clock and real-time setup
//! (`WallClock`, `sched::setup`), waking at 1 kHz on absolute deadlines and doing nothing.
//! What this shows is what the platform (kernel, hypervisor) takes from any 1 kHz loop; the
//! lateness `tka-controller run` reports should be compared with it.
//!
//! `cargo run --release -p controller --example wakeup_floor -- [SECONDS] [CPU]`

use controller::hw::Clock;
use controller::rt::{Histogram, WallClock, sched};

fn main() {
    let mut args = std::env::args().skip(1);
    let seconds: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(60);
    let cpu: Option<usize> = args.next().and_then(|s| s.parse().ok());
    let rt = sched::setup(sched::DEFAULT_PRIORITY, true, cpu);
    eprintln!("wakeup_floor: {}", rt.describe());
    let mut clock = WallClock::default();
    let period = 1_000_000u64;
    let mut lateness = Histogram::new();
    let mut over_1ms = 0u64;
    let mut deadline = clock.now_ns() + period;
    let end = deadline + seconds * 1_000_000_000;
    while deadline < end {
        clock.wait_until(deadline);
        let now = clock.now_ns();
        let late = now.saturating_sub(deadline);
        lateness.record(late);
        if late > period {
            over_1ms += 1;
        }
        // As the control loop does: a missed deadline is skipped, not caught up in a burst.
        deadline += period;
        while deadline <= now {
            deadline += period;
        }
    }
    let p = lateness.percentiles();
    println!(
        "{} wake-ups at 1 kHz: lateness p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; {} over 1 ms",
        lateness.count(),
        p.p50,
        p.p99,
        p.p999,
        p.max,
        over_1ms
    );
}
