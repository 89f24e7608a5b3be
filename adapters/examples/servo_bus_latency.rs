//! Wall time of one `ArmBus::write` (sync read of Present Current, then the
//! Goal Position and Goal Current sync writes) against the emulated bus on
//! a pseudo-terminal, and the wire time the same bytes take on a real bus.
//!
//!     cargo run --release -p apm-adapters --example servo_bus_latency -- [STEPS]
//!
//! The pty has no baud rate, so the measured time is the software's: both
//! ends' system calls and thread wake-ups. On the vehicle, add the wire time
//! printed below and each servo's Return Delay Time (XH430 default 500 µs).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use apm_adapters::arm::{ArmSink, EmulatedArmState};
use apm_adapters::dynamixel::packet::{self, instruction, BROADCAST_ID};
use apm_adapters::dynamixel::{spawn_emulated_bus, ArmBus, ServoBusConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let steps: usize = match std::env::args().nth(1) {
        Some(s) => s.parse()?,
        None => 2000,
    };
    let config = ServoBusConfig::default();
    let state = Arc::new(Mutex::new(EmulatedArmState::at([0.0; 3])));
    let link = std::env::temp_dir().join(format!("apm-servo-latency-{}", std::process::id()));
    let _bus = spawn_emulated_bus(&link, &config, Arc::clone(&state))?;
    let mut arm = ArmBus::open(
        link.to_str().ok_or("non-UTF-8 temp path")?,
        config.baud_rate,
        config,
    )?;
    arm.start()?;

    let mut times = Vec::with_capacity(steps);
    for k in 0..steps {
        let phase = k as f64 * 0.01;
        let angles = [0.3 * phase.sin(), 0.3 * phase.cos(), -0.2 * phase.sin()];
        let start = Instant::now();
        let report = arm.write(angles, [0.06, 0.28, 0.06]);
        times.push(start.elapsed());
        if report.held {
            return Err(format!("step {k} held: {:?}", report.message).into());
        }
    }
    times.sort_unstable();
    let at = |q: f64| times[((times.len() - 1) as f64 * q).round() as usize];
    println!(
        "ArmBus::write over the pty, {steps} steps: median {:.1} µs, p99 {:.1} µs, max {:.1} µs",
        micros(at(0.5)),
        micros(at(0.99)),
        micros(at(1.0))
    );

    // The bytes one step puts on the wire, from the packets themselves.
    let ids = config.ids();
    let mut read = vec![0x7E, 0, 2, 0];
    read.extend_from_slice(&ids);
    let status = packet::encode_status(1, 0, &[0, 0]).len();
    let mut positions = vec![116, 0, 4, 0];
    let mut currents = vec![102, 0, 2, 0];
    for id in ids {
        positions.extend_from_slice(&[id, 0, 8, 0, 0]);
        currents.extend_from_slice(&[id, 35, 0]);
    }
    let bytes = packet::encode(BROADCAST_ID, instruction::SYNC_READ, &read).len()
        + 3 * status
        + packet::encode(BROADCAST_ID, instruction::SYNC_WRITE, &positions).len()
        + packet::encode(BROADCAST_ID, instruction::SYNC_WRITE, &currents).len();
    for baud in [57_600u32, 1_000_000] {
        // 10 bits a byte (start, 8 data, stop).
        let wire = bytes as f64 * 10.0 / f64::from(baud);
        println!(
            "wire time of one step's {bytes} bytes at {baud} baud: {:.2} ms (+ 3 × 0.5 ms return delay)",
            wire * 1e3
        );
    }
    Ok(())
}

fn micros(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}
