//! Starts the plant script (embedded in this crate, written out at start) as a child
//! process and stops it when dropped. JSBSim runs in Python because its PyPI wheel has no
//! C++ executable; `python3 -m pip install jsbsim pymavlink` provides what it needs.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The plant script, as shipped in the repository (`plant/jsbsim_plant.py`).
pub const SCRIPT: &str = include_str!("../jsbsim_plant.py");

#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error(
        "the JSBSim plant needs python3 with the jsbsim and pymavlink packages \
         (python3 -m pip install jsbsim pymavlink): {0}"
    )]
    MissingPython(String),
    #[error("cannot start the plant: {0}")]
    Start(String),
    #[error("the plant exited: {0}")]
    Exited(String),
    #[error(transparent)]
    Io(#[from] std::io::Error),
    #[error("the plant's MAVLink link")]
    Link(#[from] vehicle::VehicleError),
    #[error("{0}")]
    Measure(String),
}

/// How to fly one plant.
#[derive(Debug, Clone)]
pub struct PlantOptions {
    /// Where the plant receives MAVLink (UDP).
    pub bind: SocketAddr,
    /// Where it sends its telemetry.
    pub peer: SocketAddr,
    pub sysid: u8,
    pub north_m: f64,
    pub east_m: f64,
    pub alt_m: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    /// Lockstep step (ms of simulated time), or None for free running at `speedup`.
    pub lockstep_ms: Option<u32>,
    pub speedup: f64,
    /// Where the script, the patched aircraft and the plant's log go.
    pub work_dir: PathBuf,
    pub python: String,
}

impl PlantOptions {
    /// One plant at the origin heading north at 40 m/s, 100 m up, on free local ports.
    pub fn local(work_dir: &Path) -> Result<PlantOptions, PlantError> {
        Ok(PlantOptions {
            bind: free_udp_port()?,
            peer: free_udp_port()?,
            sysid: 1,
            north_m: 0.0,
            east_m: 0.0,
            alt_m: 100.0,
            heading_deg: 0.0,
            speed_mps: 40.0,
            lockstep_ms: None,
            speedup: 1.0,
            work_dir: work_dir.to_path_buf(),
            python: "python3".into(),
        })
    }
}

/// A free local UDP address (bound and released: the plant or the link binds it next).
pub fn free_udp_port() -> Result<SocketAddr, PlantError> {
    Ok(UdpSocket::bind("127.0.0.1:0")?.local_addr()?)
}

/// Whether `python` can import what the plant needs; the reason when not.
pub fn check_python(python: &str) -> Result<(), PlantError> {
    let out = Command::new(python)
        .args(["-c", "import jsbsim, pymavlink"])
        .output()
        .map_err(|e| PlantError::MissingPython(format!("{python}: {e}")))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(PlantError::MissingPython(String::from_utf8_lossy(&out.stderr).trim().lines().last().unwrap_or("").into()))
    }
}

/// A running plant; stopped (SIGTERM, then SIGKILL) when dropped.
pub struct PlantProcess {
    child: Child,
    log: PathBuf,
}

impl PlantProcess {
    pub fn start(o: &PlantOptions) -> Result<PlantProcess, PlantError> {
        check_python(&o.python)?;
        std::fs::create_dir_all(&o.work_dir)?;
        let script = o.work_dir.join("jsbsim_plant.py");
        std::fs::write(&script, SCRIPT)?;
        let log = o.work_dir.join(format!("plant-{}.log", o.sysid));
        let mut c = Command::new(&o.python);
        c.arg(&script)
            .args(["--bind", &o.bind.to_string(), "--peer", &o.peer.to_string(), "--sysid", &o.sysid.to_string()])
            .args(["--north-m", &o.north_m.to_string(), "--east-m", &o.east_m.to_string()])
            .args(["--alt-m", &o.alt_m.to_string(), "--heading-deg", &o.heading_deg.to_string()])
            .args(["--speed-mps", &o.speed_mps.to_string(), "--quiet"])
            .arg("--work-dir")
            .arg(o.work_dir.join(format!("aircraft-{}", o.sysid)));
        match o.lockstep_ms {
            Some(ms) => c.args(["--lockstep", "--step-ms", &ms.to_string()]),
            None => c.args(["--speedup", &o.speedup.to_string()]),
        };
        // The plant ends with the process that started it, however that one ends (a
        // launcher stopped by SIGTERM or SIGKILL leaves no JSBSim flying on).
        #[cfg(target_os = "linux")]
        {
            use std::os::unix::process::CommandExt;
            // SAFETY: prctl is async-signal-safe and touches nothing of the parent's memory.
            unsafe {
                c.pre_exec(|| {
                    if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        let child = c
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log)?)
            .spawn()
            .map_err(|e| PlantError::Start(format!("{}: {e}", o.python)))?;
        Ok(PlantProcess { child, log })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// An error with the plant's last words if it has exited.
    pub fn check_alive(&mut self) -> Result<(), PlantError> {
        match self.child.try_wait()? {
            None => Ok(()),
            Some(status) => Err(PlantError::Exited(format!("{status}: {}", self.last_words()))),
        }
    }

    fn last_words(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        text.lines().rev().take(5).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join(" | ")
    }
}

impl Drop for PlantProcess {
    fn drop(&mut self) {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let since = Instant::now();
        while self.child.try_wait().ok().flatten().is_none() && since.elapsed() < Duration::from_secs(3) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
