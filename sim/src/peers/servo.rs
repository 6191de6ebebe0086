//! The simulated joint-servo controller: the far end of `controller::serial::ServoLink`.
//!
//! Every period (1 ms by default) on its own wall clock it reads and decodes setpoints
//! (`controller::serial::servo_wire`), applies the drive state, enforces its watchdog (powered
//! and no valid setpoint for `watchdog_ms`: power off, brake, latch the watchdog fault) and its
//! following-error limit, steps the joint model, runs the spindle as the setpoint's flag says
//! (only while following), and sends a state frame. A latched fault keeps the drives and the
//! spindle off until the host sends a power-off setpoint and the cause is gone, as
//! `docs/serial.md` specifies for the firmware.
//!
//! Protocol version 2: it also reads the operator's safety inputs — the e-stop circuit and the
//! enabling device, set from outside ([`ServoPeer::press_estop`], [`ServoPeer::hold_enabling`])
//! as a button and a switch wired to the controller would be — and reports them in status bits
//! 4 and 5. An open e-stop circuit removes drive power at once whatever the setpoints say (the
//! servo's own safe-torque-off channel); power returns only with a hold or follow setpoint
//! after a power-off setpoint received with the circuit closed again.

use std::io;
use std::sync::Arc;
use std::time::{Duration, Instant};

use controller::hw::{DriveState, Joints};
use controller::serial::serialport::TTYPort;
use controller::serial::servo_wire::{
    self as wire, Decoder, FaultCode, Message, STATE_FRAME_LEN, SeqTracker, SetpointMsg, StateMsg,
    status_bits,
};

use super::model::JointModel;
use super::{DeviceThread, Pacer, Unplug, host_gone, lock, pty_pair, read_available, write_frame};

/// Settings of the simulated servo controller (its "firmware parameters").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoPeerConfig {
    /// State period, µs. Default 1000 (1 kHz).
    pub period_us: u32,
    /// Servo watchdog: longest gap between valid setpoints while powered, ms. Default 20.
    pub watchdog_ms: u32,
    /// Largest |setpoint − position| of any joint while powered, rad. Default 0.2.
    pub following_error_rad: f64,
}

impl Default for ServoPeerConfig {
    fn default() -> Self {
        Self {
            period_us: 1000,
            watchdog_ms: 20,
            following_error_rad: 0.2,
        }
    }
}

/// What the simulated controller is doing, as seen from outside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoPeerStatus {
    /// Joint positions, rad.
    pub q_rad: Joints,
    /// The drive state applied.
    pub drive: DriveState,
    /// The spindle runs.
    pub spindle: bool,
    /// The latched fault.
    pub fault: FaultCode,
    /// Valid setpoints accepted.
    pub setpoints: u64,
    /// The newest setpoint accepted.
    pub last_setpoint: Option<SetpointMsg>,
    /// Corrupted setpoint frames dropped.
    pub rx_errors: u64,
    /// Setpoints missing (sequence gaps).
    pub lost: u64,
    /// States sent.
    pub states_sent: u64,
    /// Times the watchdog tripped.
    pub watchdog_trips: u64,
    /// Setpoints refused because a session must begin with a power-off.
    pub refused: u64,
    /// The e-stop circuit is open (the button pressed).
    pub estop_pressed: bool,
    /// The enabling device is held.
    pub enabling_held: bool,
    /// Times an open e-stop circuit removed drive power.
    pub estop_trips: u64,
    /// False once the thread ended (host gone, or unplugged).
    pub running: bool,
}

#[derive(Debug, Default)]
struct Control {
    corrupt_states: u32,
    stall: bool,
    freeze: bool,
    deaf: bool,
    hw_fault: Option<FaultCode>,
    unplug: bool,
    estop_pressed: bool,
    enabling_held: bool,
}

impl Unplug for Control {
    fn unplug(&mut self) {
        self.unplug = true;
    }
}

type Shared = super::Shared<Control, ServoPeerStatus>;

/// A running simulated servo controller. Dropping it pulls the cable and joins the thread.
#[derive(Debug)]
pub struct ServoPeer {
    dev: DeviceThread<Control, ServoPeerStatus>,
}

impl ServoPeer {
    /// Starts the device on a new pseudo-terminal pair. Returns it with the host's end of the
    /// pair (hand it to `ServoLink::with_port`, or keep it open while the driver opens
    /// [`path`](Self::path)).
    pub fn spawn<M: JointModel + 'static>(
        cfg: ServoPeerConfig,
        model: M,
    ) -> io::Result<(Self, TTYPort)> {
        let (master, slave, path) = pty_pair()?;
        let shared = Shared::new(ServoPeerStatus {
            q_rad: model.q_rad(),
            drive: DriveState::PowerOff,
            spindle: false,
            fault: FaultCode::None,
            setpoints: 0,
            last_setpoint: None,
            rx_errors: 0,
            lost: 0,
            states_sent: 0,
            watchdog_trips: 0,
            refused: 0,
            estop_pressed: false,
            enabling_held: false,
            estop_trips: 0,
            running: true,
        });
        let device = Device::new(cfg, model, master, Arc::clone(&shared));
        let dev = DeviceThread::spawn("sim-servo-peer", path, shared, move || device.run())?;
        Ok((Self { dev }, slave))
    }

    /// The host end's device path (`/dev/pts/N`).
    pub fn path(&self) -> &str {
        self.dev.path()
    }

    /// A snapshot of the device.
    pub fn status(&self) -> ServoPeerStatus {
        self.dev.status()
    }

    /// Flips one bit (inside the CRC-covered bytes) in each of the next `n` state frames.
    pub fn corrupt_states(&self, n: u32) {
        self.dev.ctl().corrupt_states += n;
    }

    /// Stops (or resumes) sending states; setpoints are still read.
    pub fn stall(&self, on: bool) {
        self.dev.ctl().stall = on;
    }

    /// Freezes (or thaws) the measurement: states keep coming, each with a new sequence
    /// number, but repeat the last measured state, the servo clock included (a controller
    /// whose measurement task hung while its link task runs). The drives keep working.
    pub fn freeze(&self, on: bool) {
        self.dev.ctl().freeze = on;
    }

    /// Stops (or resumes) reading setpoints: they pile up in the line and the watchdog
    /// sees none.
    pub fn deafen(&self, on: bool) {
        self.dev.ctl().deaf = on;
    }

    /// A hardware fault appears (amplifier, encoder…): the drives go off and the fault is
    /// latched until [`clear_fault`](Self::clear_fault) and a power-off setpoint.
    pub fn inject_fault(&self, code: FaultCode) {
        self.dev.ctl().hw_fault = Some(code);
    }

    /// The hardware fault's cause is gone (the latch still waits for a power-off setpoint).
    pub fn clear_fault(&self) {
        self.dev.ctl().hw_fault = None;
    }

    /// Presses (`true`) or releases the emergency stop wired to the controller: while pressed
    /// the drives are off (whatever the host sends) and the state frames say so (bit 4 clear).
    pub fn press_estop(&self, pressed: bool) {
        self.dev.ctl().estop_pressed = pressed;
    }

    /// Holds (`true`) or lets go of the enabling device wired to the controller (bit 5).
    pub fn hold_enabling(&self, held: bool) {
        self.dev.ctl().enabling_held = held;
    }

    /// Pulls the cable: closes the device's end and waits for the thread.
    pub fn unplug(mut self) {
        self.dev.stop();
    }
}

/// The device's state, owned by its thread.
struct Device<M> {
    cfg: ServoPeerConfig,
    model: M,
    port: TTYPort,
    shared: Arc<Shared>,
    decoder: Decoder,
    rx_seq: SeqTracker,
    drive: DriveState,
    target: Joints,
    ff: Joints,
    fault: FaultCode,
    ack_seq: u16,
    tx_seq: u16,
    last_setpoint: Option<Instant>,
    /// A power-off opened the present session.
    session_open: bool,
    /// The spindle flag of the newest applied setpoint.
    spindle: bool,
    /// The measurement repeated while frozen: servo clock, positions, velocities.
    frozen: Option<(u32, Joints, Joints)>,
    /// The e-stop circuit opened since the last power-off setpoint received with it closed:
    /// hold and follow are not applied.
    estop_latched: bool,
    /// The inputs as last read.
    estop_pressed: bool,
    enabling_held: bool,
    status: ServoPeerStatus,
    flips: u32,
}

impl<M: JointModel> Device<M> {
    fn new(cfg: ServoPeerConfig, model: M, port: TTYPort, shared: Arc<Shared>) -> Self {
        let status = *lock(&shared.status);
        Self {
            cfg,
            target: model.q_rad(),
            model,
            port,
            shared,
            decoder: Decoder::for_setpoints(),
            rx_seq: SeqTracker::default(),
            drive: DriveState::PowerOff,
            ff: [0.0; 6],
            fault: FaultCode::None,
            ack_seq: 0,
            tx_seq: 0,
            last_setpoint: None,
            status,
            flips: 0,
            session_open: false,
            spindle: false,
            frozen: None,
            estop_latched: false,
            estop_pressed: false,
            enabling_held: false,
        }
    }

    fn run(mut self) {
        let period = Duration::from_micros(u64::from(self.cfg.period_us.max(100)));
        let mut pacer = Pacer::new(period);
        let mut last_step = Instant::now();
        loop {
            let (stall, deaf, hw_fault, corrupt, unplug, freeze) = {
                let mut c = lock(&self.shared.ctl);
                let corrupt = c.corrupt_states > 0 && !c.stall;
                if corrupt {
                    c.corrupt_states -= 1;
                }
                self.estop_pressed = c.estop_pressed;
                self.enabling_held = c.enabling_held;
                (c.stall, c.deaf, c.hw_fault, corrupt, c.unplug, c.freeze)
            };
            if !freeze {
                self.frozen = None;
            }
            // The e-stop's own channel: an open circuit removes power before anything else.
            self.estop_channel();
            if unplug {
                break;
            }
            if !deaf && self.receive().is_err() {
                break;
            }
            let now = Instant::now();
            self.supervise(now, hw_fault);
            let dt_s = now.duration_since(last_step).as_secs_f64();
            last_step = now;
            self.model
                .spindle(self.spindle && self.drive == DriveState::Follow);
            self.model.step(&self.target, &self.ff, self.drive, dt_s);
            if self.drive != DriveState::PowerOff {
                let q = self.model.q_rad();
                let off =
                    (0..6).any(|j| (self.target[j] - q[j]).abs() > self.cfg.following_error_rad);
                if off {
                    self.latch(FaultCode::FollowingError);
                }
            }
            // Publish before sending, so that whoever sees this state sees this status too.
            self.publish();
            if !stall {
                match self.send_state(pacer.t_s(), corrupt, freeze) {
                    Ok(()) => {}
                    Err(e) if host_gone(&e) => break,
                    Err(_) => {}
                }
            }
            self.publish();
            pacer.wait();
        }
        self.status.running = false;
        self.publish();
    }

    /// Reads and applies what the host sent; `Err` when the host is gone.
    fn receive(&mut self) -> io::Result<()> {
        loop {
            let space = self.decoder.space();
            let room = space.len();
            let n = match read_available(&mut self.port, space) {
                Ok(n) => n,
                Err(e) if host_gone(&e) => return Err(e),
                Err(_) => 0,
            };
            self.decoder.filled(n);
            while let Some(r) = self.decoder.next_frame() {
                match r {
                    Ok(Message::Setpoint(seq, sp)) => self.on_setpoint(seq, sp),
                    Ok(Message::State(..)) | Err(_) => self.status.rx_errors += 1,
                }
            }
            if n < room {
                return Ok(());
            }
        }
    }

    /// Sessions and sequence numbers: after power-up or a gap longer than the watchdog time,
    /// any sequence number starts a new session, whose first applied setpoint must be a
    /// power-off (a host that comes back cannot power the arm with its first frame).
    fn on_setpoint(&mut self, seq: u16, sp: SetpointMsg) {
        let watchdog = Duration::from_millis(u64::from(self.cfg.watchdog_ms));
        if self.last_setpoint.is_none_or(|t| t.elapsed() > watchdog) {
            self.rx_seq.reset();
            self.session_open = false;
        }
        if !self.rx_seq.accept(seq) {
            return;
        }
        if self.rx_seq.take_restart() {
            // A host numbering afresh within the watchdog time (`SeqTracker::accept`) is a new
            // session too: not a continuation the old session's power would carry over to.
            self.session_open = false;
        }
        self.last_setpoint = Some(Instant::now());
        if !self.session_open {
            if sp.drive != DriveState::PowerOff {
                self.status.refused += 1;
                return;
            }
            self.session_open = true;
        }
        self.apply(seq, sp);
    }

    fn apply(&mut self, seq: u16, sp: SetpointMsg) {
        self.ack_seq = seq;
        self.status.setpoints += 1;
        self.status.last_setpoint = Some(sp);
        self.status.lost = self.rx_seq.lost;
        match sp.drive {
            DriveState::PowerOff => {
                self.drive = DriveState::PowerOff;
                self.spindle = false;
                self.target = self.model.q_rad();
                self.ff = [0.0; 6];
                let (hw, estop) = {
                    let c = lock(&self.shared.ctl);
                    (c.hw_fault, c.estop_pressed)
                };
                if hw.is_none() {
                    self.fault = FaultCode::None;
                }
                if !estop {
                    self.estop_latched = false;
                }
            }
            // The e-stop keeps the drives off until a power-off after its release.
            DriveState::Hold | DriveState::Follow if self.estop_latched => {}
            DriveState::Hold | DriveState::Follow if self.fault == FaultCode::None => {
                self.drive = sp.drive;
                self.spindle = sp.spindle && sp.drive == DriveState::Follow;
                self.target = sp.q_rad;
                self.ff = if sp.drive == DriveState::Follow {
                    sp.qd_rad_s
                } else {
                    [0.0; 6]
                };
            }
            // A latched fault keeps the drives off until a power-off setpoint.
            DriveState::Hold | DriveState::Follow => {}
        }
    }

    /// The e-stop circuit: open, it powers the drives off and latches until a power-off
    /// setpoint arrives with the circuit closed.
    fn estop_channel(&mut self) {
        if !self.estop_pressed {
            return;
        }
        if !self.estop_latched {
            self.estop_latched = true;
            self.status.estop_trips += 1;
        }
        self.drive = DriveState::PowerOff;
        self.ff = [0.0; 6];
    }

    /// The watchdog and injected hardware faults.
    fn supervise(&mut self, now: Instant, hw_fault: Option<FaultCode>) {
        if let Some(code) = hw_fault {
            self.latch(code);
        }
        if self.drive != DriveState::PowerOff {
            let silent = self
                .last_setpoint
                .map_or(Duration::MAX, |t| now.duration_since(t));
            if silent > Duration::from_millis(u64::from(self.cfg.watchdog_ms)) {
                self.status.watchdog_trips += 1;
                self.latch(FaultCode::Watchdog);
            }
        }
    }

    /// Latches `code` (the first fault wins) and powers off with the brakes on.
    fn latch(&mut self, code: FaultCode) {
        if self.fault == FaultCode::None {
            self.fault = code;
        }
        self.drive = DriveState::PowerOff;
        self.spindle = false;
        self.ff = [0.0; 6];
    }

    fn send_state(&mut self, t_s: f64, corrupt: bool, freeze: bool) -> io::Result<()> {
        let powered = self.drive != DriveState::PowerOff;
        let mut status = if powered {
            status_bits::POWERED
        } else {
            status_bits::BRAKES
        };
        if self.fault != FaultCode::None {
            status |= status_bits::FAULT;
        }
        if self.fault == FaultCode::Watchdog {
            status |= status_bits::WATCHDOG;
        }
        let now = (
            (t_s * 1e6) as u64 as u32,
            self.model.q_rad(),
            self.model.qd_rad_s(),
        );
        let (servo_time_us, q_rad, qd_rad_s) = if freeze {
            *self.frozen.get_or_insert(now)
        } else {
            now
        };
        if !self.estop_pressed {
            status |= status_bits::ESTOP_CLEAR;
        }
        if self.enabling_held {
            status |= status_bits::ENABLE_HELD;
        }
        let msg = StateMsg {
            status,
            drive: self.drive,
            fault: self.fault,
            ack_seq: self.ack_seq,
            rx_errors: self.status.rx_errors as u16,
            servo_time_us,
            q_rad,
            qd_rad_s,
        };
        self.tx_seq = self.tx_seq.wrapping_add(1);
        let mut frame = [0u8; STATE_FRAME_LEN];
        if wire::encode_state(self.tx_seq, &msg, &mut frame).is_err() {
            // A model out of the wire's range: send nothing, as a broken encoder would.
            return Ok(());
        }
        if corrupt {
            // Somewhere in the CRC-covered bytes, a different bit each time.
            let covered = (STATE_FRAME_LEN - 2) * 8;
            let bit = (self.flips as usize * 97 + 13) % covered;
            self.flips += 1;
            frame[2 + bit / 8] ^= 1 << (bit % 8);
        }
        if write_frame(&mut self.port, &frame)? {
            self.status.states_sent += 1;
        }
        Ok(())
    }

    fn publish(&mut self) {
        self.status.q_rad = self.model.q_rad();
        self.status.drive = self.drive;
        self.status.spindle = self.spindle && self.drive == DriveState::Follow;
        self.status.fault = self.fault;
        self.status.estop_pressed = self.estop_pressed;
        self.status.enabling_held = self.enabling_held;
        *lock(&self.shared.status) = self.status;
    }
}
