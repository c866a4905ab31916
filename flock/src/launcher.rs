//! The process launcher: starts the run's processes (simulator, leader, follower, learner,
//! gateway) as this same binary and keeps them, so that an error path leaves none behind.
//! Used by every command that starts processes; imports no command.

use anyhow::{Context, Result, bail};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// A command that starts process `kind` (simulator, leader, follower, learner or gateway)
/// as this same binary: `flock <kind> ...`, so the processes are always the build of the
/// `flock` that launches them.
pub fn process(kind: &str) -> Result<Command> {
    let me = std::env::current_exe().context("cannot locate the flock binary")?;
    let mut c = Command::new(me);
    c.arg(kind);
    Ok(c)
}

/// Kills the children that are still running when dropped (an error path must not leave
/// processes behind).
pub struct Flock(pub Vec<(String, Child)>);

impl Flock {
    /// Starts a child and remembers it for the Ctrl-C handler.
    pub fn spawn(&mut self, name: &str, cmd: &mut Command) -> Result<()> {
        crate::interrupt::install(false);
        let child = cmd.spawn().with_context(|| format!("cannot start the {name}"))?;
        crate::interrupt::register_child(child.id());
        self.0.push((name.to_string(), child));
        Ok(())
    }

    /// Starts child `i` again (the old one has exited) under the same name.
    pub fn replace(&mut self, i: usize, cmd: &mut Command) -> Result<()> {
        let name = self.0[i].0.clone();
        let child = cmd.spawn().with_context(|| format!("cannot start the {name} again"))?;
        crate::interrupt::register_child(child.id());
        self.0[i].1 = child;
        Ok(())
    }

    /// Waits (up to `grace` in all) for every child but the first to exit successfully,
    /// returning each one's name and standard output.
    pub fn wait_rest(&mut self, grace: Duration) -> Result<Vec<(String, String)>> {
        let deadline = Instant::now() + grace;
        let mut outs = Vec::new();
        for (name, c) in self.0.iter_mut().skip(1) {
            loop {
                match c.try_wait()? {
                    Some(s) if s.success() => break,
                    Some(s) => bail!("{name} failed ({s})"),
                    None if Instant::now() > deadline => bail!("{name} did not stop after the simulator finished"),
                    None => std::thread::sleep(Duration::from_millis(20)),
                }
            }
            let mut out = String::new();
            if let Some(mut o) = c.stdout.take() {
                use std::io::Read;
                o.read_to_string(&mut out)?;
            }
            outs.push((name.clone(), out));
        }
        Ok(outs)
    }
}

impl Drop for Flock {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            if let Ok(None) = c.try_wait() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}
