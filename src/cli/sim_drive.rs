//! `odoless sim drive`: the simulator without the algorithms, driven open loop with fixed wheel
//! speeds; prints the final true pose and the contacts.

use odoless_robot::{Drive, WheelCmd};
use std::path::PathBuf;

/// Arguments of `odoless sim drive`.
#[derive(clap::Args, Debug)]
pub struct DriveArgs {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Left wheel speed, m/s (clamped to the robot's limit).
    #[arg(long, allow_hyphen_values = true)]
    pub left: f64,
    /// Right wheel speed, m/s (clamped to the robot's limit).
    #[arg(long, allow_hyphen_values = true)]
    pub right: f64,
    /// Simulated time to drive, seconds (at most 3600).
    #[arg(long)]
    pub seconds: f64,
    /// Seed; default: the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// The longest open-loop drive `sim drive` takes, simulated seconds (an hour).
pub const MAX_DRIVE_S: f64 = 3600.0;

/// Drives open loop and prints the final true pose and the contacts.
pub fn run(args: &DriveArgs) -> anyhow::Result<()> {
    if !(args.seconds.is_finite() && (0.0..=MAX_DRIVE_S).contains(&args.seconds)) {
        anyhow::bail!(
            "--seconds must lie in 0..={MAX_DRIVE_S} (simulated seconds), got {}",
            args.seconds
        );
    }
    for (name, v) in [("--left", args.left), ("--right", args.right)] {
        anyhow::ensure!(
            v.is_finite(),
            "{name} must be a finite speed in m/s, got {v}"
        );
    }
    let (scenario, mut sim) = crate::scenario::load_sim(&args.scenario, args.seed)?;
    let start = sim.true_pose();
    sim.command(WheelCmd::new(args.left, args.right))?;
    sim.advance(args.seconds);
    sim.stop()?;
    let c = sim.contacts();
    outln!("{}: drove {:.3} s simulated", scenario.name, sim.time_s())?;
    outln!("start pose: {start}")?;
    outln!("final pose: {}", sim.true_pose())?;
    outln!(
        "contacts: {} (steps in contact {}, touching now: {})",
        c.events,
        c.steps_in_contact,
        if c.touching { "yes" } else { "no" }
    )?;
    Ok(())
}
