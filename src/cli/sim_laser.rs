//! `odoless sim laser`: the simulated laser served as a UTM-30LX over a pty or TCP, so any SCIP
//! 2.0 client — the project's own driver, urg_library, hokuyolx — can talk to the simulator as
//! it would to the real sensor. The protocol server is `odoless_hw::VirtualUtm`, generic over
//! any `Laser`; here it is wired to the scenario's `Sim`. The simulator advances one scan period
//! for each scan the device measures (scip2.md §10: one per 25 ms while a client scans).

use crate::cli::exit::{served_exit_code, stop_on_ctrl_c};
use anyhow::Context;
use odoless_hw::{PtyDevice, VirtualUtm, serve_pty, serve_tcp};
use std::net::TcpListener;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `odoless sim laser`.
#[derive(clap::Args, Debug)]
pub struct SimLaserArgs {
    /// Scenario file (TOML), e.g. scenarios/paper-arena.toml.
    pub scenario: PathBuf,
    /// Create a pseudo-terminal and symlink it at this path (a stand-in for /dev/ttyACM0).
    #[arg(long, conflicts_with = "tcp", required_unless_present = "tcp")]
    pub pty: Option<PathBuf>,
    /// Listen on this TCP address, as the Ethernet models do (e.g. 127.0.0.1:10940; port 0
    /// picks a free port, printed on start).
    #[arg(long)]
    pub tcp: Option<String>,
    /// Seed of the noise; default: the scenario's seed.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// Serves until Ctrl-C (exit 130; the pty's link removed) or killed. The first line on stdout
/// says where (`listening on ADDR` or `serving on PATH`), for scripts and tests.
pub fn run(args: &SimLaserArgs) -> anyhow::Result<ExitCode> {
    let (scenario, sim) = crate::scenario::load_sim(&args.scenario, args.seed)?;
    let mut device = VirtualUtm::new(sim);
    let stop = stop_on_ctrl_c()?;
    let end = if let Some(path) = &args.pty {
        let mut pty = PtyDevice::create(Some(path))
            .with_context(|| format!("cannot create a pty at {}", path.display()))?;
        outln!(
            "serving on {} ({}): scenario {} as a UTM-30LX",
            pty.path().display(),
            pty.slave_path().display(),
            scenario.name
        )?;
        serve_pty(&mut device, &mut pty, stop, |arrived| {
            errln!("client {}", if arrived { "connected" } else { "left" });
        })?
    } else {
        let addr = args.tcp.as_deref().unwrap_or("127.0.0.1:10940");
        let listener =
            TcpListener::bind(addr).with_context(|| format!("cannot listen on {addr}"))?;
        outln!(
            "listening on {}: scenario {} as a UTM-30LX",
            listener.local_addr()?,
            scenario.name
        )?;
        serve_tcp(&mut device, &listener, stop, |peer| match peer {
            Some(p) => errln!("client {p} connected"),
            None => errln!("client left"),
        })?
    };
    let st = device.stats();
    errln!(
        "{end:?}: {} commands, {} scans sent",
        st.commands,
        st.scans_sent
    );
    Ok(served_exit_code(stop))
}
