//! Conformance with a third-party SCIP 2.0 client: `hokuyolx` 0.9.0 from PyPI talks to
//! `odoless sim laser --tcp 127.0.0.1:0`, and the scans it receives equal the simulator's.
//!
//! The test sets up its own Python environment (a venv under the target directory with
//! `hokuyolx==0.9.0` and its numpy, built once and reused); it needs `python3` (3.8 or later,
//! with `venv` and `pip`) and PyPI. If any of that is missing it fails with the reason — it
//! never skips silently. `ODOLESS_PYTHON` overrides the interpreter.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

mod hw_common;
mod py_common;
use hw_common::{SCENARIO, VirtualLaser};

const HOKUYOLX: &str = "hokuyolx==0.9.0";

/// The venv's python with hokuyolx, created on first use ([`py_common::venv_python`]).
fn venv_python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| py_common::venv_python("hokuyolx-0.9.0-venv", &[HOKUYOLX]))
}

/// What the client does, in order: the constructor (`PP`, `BM`; its time sync needs `%ST`,
/// which a UTM-30LX lacks, so `tsync=False`), `VV`, `II`, one `GD`, five `MD` scans, `BM`
/// again (a finite `MD` switches the laser off), five `ME` scans, `TM0`/`TM1`×3/`TM2`, then
/// the UST-series commands hokuyolx has and a UTM-30LX does not answer in any source
/// (scip2.md §5.2, §5.7, §5.9; the recorded real session has none): `%ST` (`laser_state`),
/// `GE` (`get_intens`), `RT` (`partial_reset`), `RB` (`reboot`), each refused with `0E` and
/// the device unharmed: an endless `MD` for four scans, `QT`, `RS`. Last, a second client with
/// `tsync=True`, whose constructor sends `%ST` and fails on the `0E`.
const CLIENT: &str = r#"
import json, sys, time
from hokuyolx import HokuyoLX
from hokuyolx.exceptions import HokuyoException, HokuyoStatusException

laser = HokuyoLX(addr=("127.0.0.1", int(sys.argv[1])), tsync=False, convert_time=False)
out = {"params": {k: getattr(laser, k) for k in
                  ["dmin", "dmax", "ares", "amin", "amax", "aforw", "scan_freq", "model"]}}
out["version"] = laser.version()
out["state"] = laser.sensor_state()
scans = []
ts, d = laser.get_dist()
scans.append(["GD", int(ts), d.tolist(), None])
for d, ts, pending in laser.iter_dist(5):
    scans.append(["MD", int(ts), d.tolist(), None, int(pending)])
out["reactivate"] = laser.activate()
for s, ts, pending in laser.iter_intens(5):
    scans.append(["ME", int(ts), s[:, 0].tolist(), s[:, 1].tolist(), int(pending)])
laser.tsync_enter()
tm = []
for _ in range(3):
    tm.append([time.time(), int(laser.tsync_get())])
    time.sleep(0.05)
laser.tsync_exit()
out["tm"] = tm
def status_of(f):
    try:
        f()
        return "accepted"
    except HokuyoStatusException as e:
        return e.code
    except HokuyoException as e:
        return "error: " + str(e)
out["st"] = status_of(laser.laser_state)
out["ge"] = status_of(laser.get_intens)
out["rt"] = status_of(laser.partial_reset)
out["rb"] = status_of(laser.reboot)
n = 0
for d, ts, pending in laser.iter_dist():
    scans.append(["MD0", int(ts), d.tolist(), None, int(pending)])
    n += 1
    if n == 4:
        break
laser.standby()
laser.reset()
laser.close()
out["scans"] = scans
out["tsync"] = status_of(lambda: HokuyoLX(addr=("127.0.0.1", int(sys.argv[1])), tsync=True))
print(json.dumps(out))
"#;

#[test]
fn hokuyolx_receives_the_simulator_scans() {
    let py = venv_python();
    let seed = 5;
    let device = VirtualLaser::start(seed, &["--tcp", "127.0.0.1:0"]);
    let port = device
        .at
        .strip_prefix("127.0.0.1:")
        .and_then(|p| p.parse::<u16>().ok())
        .unwrap_or_else(|| panic!("not a loopback address: {}", device.at));
    let script = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hokuyolx_client.py");
    std::fs::write(&script, CLIENT).unwrap();
    let out = Command::new(py)
        .arg(&script)
        .arg(port.to_string())
        .output()
        .expect("run the hokuyolx client");
    drop(device);
    assert!(
        out.status.success(),
        "hokuyolx client failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("the client's JSON");

    // PP as hokuyolx understood it.
    let p = &v["params"];
    assert_eq!(p["model"], "UTM-30LX(Hokuyo Automatic Co.,Ltd.)");
    assert_eq!(p["dmin"], 23);
    assert_eq!(p["dmax"], 60000);
    assert_eq!(p["ares"], 1440);
    assert_eq!(p["amax"], 1080);
    assert_eq!(p["aforw"], 540);
    assert_eq!(p["scan_freq"], 40);
    assert_eq!(v["version"]["PROD"], "SOKUIKI Sensor TOP-URG UTM-30LX");
    assert_eq!(v["state"]["STAT"], "Sensor works well.");
    assert_eq!(v["state"]["SBPS"], "USB Full Speed");
    // BM after a finite MD: the laser had gone off, so 00.
    assert_eq!(v["reactivate"][0], 0);
    // Commands a UTM-30LX lacks.
    assert_eq!(v["st"], "0E");
    assert_eq!(v["ge"], "0E");
    assert_eq!(v["rt"], "0E");
    // reboot() wants 01 to its first RB; a UTM-30LX has no RB.
    let rb = v["rb"].as_str().unwrap_or_default();
    assert!(rb.contains("first step") && rb.contains("0E"), "{rb}");
    // tsync=True: the constructor's laser_state (%ST) is refused the same way.
    assert_eq!(v["tsync"], "0E");
    // TM1 follows the host clock (the device clock runs in real time).
    let tm = v["tm"].as_array().unwrap();
    for w in tm.windows(2) {
        let host_ms = (w[1][0].as_f64().unwrap() - w[0][0].as_f64().unwrap()) * 1000.0;
        let dev_ms = (w[1][1].as_i64().unwrap() - w[0][1].as_i64().unwrap()) as f64;
        assert!(
            (dev_ms - host_ms).abs() < 40.0,
            "TM1 {dev_ms} ms vs host {host_ms} ms"
        );
    }

    // The scans, in order, are the simulator's first scans with the same seed.
    let scans = v["scans"].as_array().unwrap();
    assert_eq!(scans.len(), 1 + 5 + 5 + 4);
    let (_, mut sim) = odoless::scenario::load_sim(Path::new(SCENARIO), Some(seed)).unwrap();
    use odoless_robot::Laser;
    for (i, s) in scans.iter().enumerate() {
        let want = sim.next_scan().unwrap();
        let kind = s[0].as_str().unwrap();
        let ranges: Vec<u32> = serde_json::from_value(s[2].clone()).unwrap();
        assert_eq!(ranges, want.ranges_mm, "scan {i} ({kind}): ranges");
        if kind == "ME" {
            let intens: Vec<u32> = serde_json::from_value(s[3].clone()).unwrap();
            assert_eq!(Some(intens), want.intensities, "scan {i}: intensities");
        }
    }
    // Issue 16 item 6: the intensities hokuyolx reads from ME are the model's, so they change
    // from scan to scan (noise) and from beam to beam (range, incidence, surface).
    let me: Vec<Vec<u32>> = scans
        .iter()
        .filter(|s| s[0] == "ME")
        .map(|s| serde_json::from_value(s[3].clone()).unwrap())
        .collect();
    assert!(me.len() >= 2, "{} ME scans", me.len());
    assert!(me.windows(2).all(|w| w[0] != w[1]), "ME intensities repeat");
    let distinct: std::collections::BTreeSet<u32> = me[0].iter().copied().collect();
    assert!(
        distinct.len() > 100,
        "{} distinct intensities",
        distinct.len()
    );
    // Remaining counts of the finite streams, and live timestamps.
    let pending: Vec<i64> = scans[1..6].iter().map(|s| s[4].as_i64().unwrap()).collect();
    assert_eq!(pending, [4, 3, 2, 1, 0]);
    for w in scans[1..6].windows(2) {
        let dt = w[1][1].as_i64().unwrap() - w[0][1].as_i64().unwrap();
        assert!((15..1000).contains(&dt), "MD timestamps {dt} ms apart");
    }
}
