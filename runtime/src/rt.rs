//! The opt-in real-time mode of a loop (`--rt`): the loop thread alone under SCHED_FIFO,
//! the whole process's memory locked (`mlockall`, so that no page fault stalls a step),
//! and, with `--rt-cpu`, the loop thread pinned to one CPU. Everything is checked at
//! start-up, before any peer is contacted, so that a missing privilege is one line
//! ([`RtError`]) and an input error rather than a run that silently is not real-time.

use nix::errno::Errno;
use nix::sched::{sched_getaffinity, sched_setaffinity, CpuSet};
use nix::sys::mman::{mlockall, MlockAllFlags};
use nix::unistd::Pid;
use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, NormalThreadSchedulePolicy, RealtimeThreadSchedulePolicy,
    ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// The real-time flags every loop-running binary shares.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RtArgs {
    /// Real-time mode: the loop thread under SCHED_FIFO at --rt-priority, all memory
    /// locked, the loop thread pinned to --rt-cpu if given. Needs root, or CAP_SYS_NICE
    /// and CAP_IPC_LOCK, or RLIMIT_RTPRIO and RLIMIT_MEMLOCK large enough (`ulimit -r`,
    /// `ulimit -l`); refused with one line otherwise.
    #[arg(long)]
    pub rt: bool,
    /// SCHED_FIFO priority of the loop thread with --rt (1-98; 99 is the kernel's own).
    #[arg(long, default_value_t = DEFAULT_PRIORITY, value_parser = clap::value_parser!(u8).range(1..=98))]
    pub rt_priority: u8,
    /// Pin the loop thread to this CPU with --rt (default: wherever the kernel puts it).
    #[arg(long)]
    pub rt_cpu: Option<usize>,
}

/// The loop thread's SCHED_FIFO priority unless `--rt-priority` says otherwise: above
/// the kernel's threaded interrupt handlers (50), below its own watchdogs (99).
pub const DEFAULT_PRIORITY: u8 = 80;

impl Default for RtArgs {
    /// Off, with the command line's defaults.
    fn default() -> Self {
        Self { rt: false, rt_priority: DEFAULT_PRIORITY, rt_cpu: None }
    }
}

/// Why real-time mode cannot be had: each names the flag and, for a missing privilege,
/// what would grant it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RtError {
    #[error("--rt-priority {0}: must be 1 to 98")]
    Priority(u8),
    #[error("--rt-priority: {0}")]
    PriorityValue(String),
    #[error(
        "--rt: cannot lock memory (mlockall: {}); needs root or CAP_IPC_LOCK, or a larger RLIMIT_MEMLOCK (ulimit -l)",
        .0.desc()
    )]
    LockMemory(Errno),
    #[error("--rt-cpu {cpu}: this process may run only on CPUs {allowed:?}")]
    CpuNotAllowed { cpu: usize, allowed: Vec<usize> },
    #[error("cannot read the CPU affinity: {0}")]
    Affinity(Errno),
    /// The probe thread could not be started (the system's reason).
    #[error("--rt: cannot start a thread: {0}")]
    Thread(String),
    #[error("--rt: the probe thread panicked")]
    ProbePanicked,
    /// SCHED_FIFO refused at `priority`, for the system's reason `why`.
    #[error(
        "--rt: SCHED_FIFO at priority {priority} is not permitted ({why}); needs root or CAP_SYS_NICE, or RLIMIT_RTPRIO >= {priority} (ulimit -r)"
    )]
    Fifo { priority: u8, why: String },
    #[error("--rt-cpu {cpu}: {why}")]
    Cpu { cpu: usize, why: Errno },
    #[error("--rt-cpu {cpu}: cannot pin the loop thread ({why})")]
    Pin { cpu: usize, why: Errno },
    /// `/proc/thread-self/stat` could not be read (the system's reason).
    #[error("/proc/thread-self/stat: {0}")]
    ThreadStat(String),
    #[error("/proc/thread-self/stat: no policy field")]
    NoPolicyField,
}

/// Real-time mode, checked: what a loop thread enters with [`RealTime::enter`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RealTime {
    priority: u8,
    cpu: Option<usize>,
}

impl RtArgs {
    /// The flags as given to a child process (empty without `--rt`).
    pub fn to_args(&self) -> Vec<String> {
        if !self.rt {
            return vec![];
        }
        let mut a = vec!["--rt".to_string(), "--rt-priority".into(), self.rt_priority.to_string()];
        if let Some(c) = self.rt_cpu {
            a.extend(["--rt-cpu".into(), c.to_string()]);
        }
        a
    }

    /// Without `--rt`, `None`. With it: locks the process's memory, current and future,
    /// then [`RtArgs::probe`]s; the error says what is missing.
    pub fn prepare(&self) -> Result<Option<RealTime>, RtError> {
        if !self.rt {
            return Ok(None);
        }
        if self.rt_priority == 0 || self.rt_priority > 98 {
            return Err(RtError::Priority(self.rt_priority));
        }
        mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(RtError::LockMemory)?;
        self.probe().map(Some)
    }

    /// Checks, without locking any memory, that this process may run a thread under
    /// SCHED_FIFO at the priority and on the CPU asked for: a probe thread takes the
    /// policy and ends, so the check leaves no thread behind under SCHED_FIFO.
    pub fn probe(&self) -> Result<RealTime, RtError> {
        let rt = RealTime { priority: self.rt_priority, cpu: self.rt_cpu };
        if let Some(cpu) = rt.cpu {
            let allowed = allowed_cpus()?;
            if !allowed.contains(&cpu) {
                return Err(RtError::CpuNotAllowed { cpu, allowed });
            }
        }
        std::thread::Builder::new()
            .name("rt-probe".into())
            .spawn(move || rt.enter().map(drop))
            .map_err(|e| RtError::Thread(e.to_string()))?
            .join()
            .map_err(|_| RtError::ProbePanicked)??;
        Ok(rt)
    }
}

impl RealTime {
    /// Puts the calling thread under SCHED_FIFO (and on its CPU); the guard puts it back
    /// under the normal policy when dropped, for threads that outlive their loop.
    pub fn enter(self) -> Result<RtGuard, RtError> {
        let value = ThreadPriorityValue::try_from(self.priority).map_err(RtError::PriorityValue)?;
        let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
        set_thread_priority_and_policy(thread_native_id(), ThreadPriority::Crossplatform(value), fifo).map_err(
            |e| {
                let why = match e {
                    thread_priority::Error::OS(code) => Errno::from_raw(code).desc().to_string(),
                    other => other.to_string(),
                };
                RtError::Fifo { priority: self.priority, why }
            },
        )?;
        let guard = RtGuard { _not_send: std::marker::PhantomData };
        if let Some(cpu) = self.cpu {
            let mut set = CpuSet::new();
            set.set(cpu).map_err(|why| RtError::Cpu { cpu, why })?;
            sched_setaffinity(Pid::from_raw(0), &set).map_err(|why| RtError::Pin { cpu, why })?;
        }
        Ok(guard)
    }
}

/// The calling thread under SCHED_FIFO until dropped (on the thread that entered).
#[derive(Debug)]
pub struct RtGuard {
    _not_send: std::marker::PhantomData<*const ()>,
}

impl Drop for RtGuard {
    fn drop(&mut self) {
        let normal = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other);
        let _ = set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(0u8.try_into().unwrap_or_default()),
            normal,
        );
        if let Ok(all) = allowed_cpus_set() {
            let _ = sched_setaffinity(Pid::from_raw(0), &all);
        }
    }
}

/// The niceness of a recording thread ([`yield_to_the_loop`]).
pub const WRITER_NICE: i32 = 10;

/// Lowers the calling thread (a recorder's writer) to niceness [`WRITER_NICE`], so that
/// the loop's thread, at 0, takes the CPU from it at once when they contend (on a
/// machine with fewer cores than busy threads), while it keeps a share under load: a
/// writer's burst of formatting delays no step. Best effort: a system that refuses
/// leaves it as it was.
pub fn yield_to_the_loop() {
    // The crate maps priority 22 of 0..=99 to niceness 10 under SCHED_OTHER.
    let Ok(value) = ThreadPriorityValue::try_from(22u8) else { return };
    let normal = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other);
    let _ = set_thread_priority_and_policy(thread_native_id(), ThreadPriority::Crossplatform(value), normal);
}

/// The CPUs the process may run on (its affinity at start-up, from the main thread's
/// point of view: the calling thread's).
fn allowed_cpus() -> Result<Vec<usize>, RtError> {
    let set = allowed_cpus_set()?;
    Ok((0..CpuSet::count()).filter(|&c| set.is_set(c).unwrap_or(false)).collect())
}

fn allowed_cpus_set() -> Result<CpuSet, RtError> {
    sched_getaffinity(Pid::from_raw(0)).map_err(RtError::Affinity)
}

/// The scheduling policy and real-time priority of the calling thread as the kernel
/// reports them (`1`, the priority, under SCHED_FIFO; `0`, `0` under SCHED_OTHER), from
/// fields 41 and 40 of `/proc/thread-self/stat`.
pub fn current_policy() -> Result<(i32, i32), RtError> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").map_err(|e| RtError::ThreadStat(e.to_string()))?;
    // Fields after the command name (which may hold spaces) start at field 3.
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or_default();
    let field = |n: usize| rest.split_whitespace().nth(n - 3).and_then(|f| f.parse().ok());
    match (field(41), field(40)) {
        (Some(policy), Some(priority)) => Ok((policy, priority)),
        _ => Err(RtError::NoPolicyField),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The calling thread's niceness, field 19 of `/proc/thread-self/stat`.
    fn niceness() -> i32 {
        let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
        let rest = stat.rsplit_once(')').map(|(_, r)| r.to_string()).unwrap();
        rest.split_whitespace().nth(19 - 3).unwrap().parse().unwrap()
    }

    #[test]
    fn a_writer_thread_yields_to_the_loop_at_niceness_ten_and_no_other_thread_does() {
        let before = niceness();
        let writer = std::thread::spawn(|| {
            yield_to_the_loop();
            (niceness(), current_policy().unwrap())
        });
        assert_eq!(writer.join().unwrap(), (WRITER_NICE, (0, 0)), "SCHED_OTHER at nice 10");
        assert_eq!(niceness(), before, "the spawning thread keeps its own");
    }

    #[test]
    fn without_rt_nothing_is_prepared_and_no_flag_is_passed_on() {
        let off = RtArgs::default();
        assert_eq!(off.prepare(), Ok(None));
        assert_eq!(off.rt_priority, DEFAULT_PRIORITY, "the same default as the command line's");
        assert!(off.to_args().is_empty());
        let on = RtArgs { rt: true, rt_priority: 70, rt_cpu: Some(1) };
        assert_eq!(on.to_args(), ["--rt", "--rt-priority", "70", "--rt-cpu", "1"]);
    }

    #[test]
    fn a_cpu_the_process_may_not_use_is_refused_naming_it() {
        let far = CpuSet::count() + 3;
        let e = RtArgs { rt: true, rt_priority: 80, rt_cpu: Some(far) }.probe().unwrap_err().to_string();
        assert!(e.starts_with(&format!("--rt-cpu {far}: this process may run only on CPUs")), "{e}");
    }

    /// With the privilege (root here), a thread enters SCHED_FIFO and leaves it when the
    /// guard drops; without it the error names what is missing (the test accepts either,
    /// asserting what each must say).
    #[test]
    fn a_thread_enters_fifo_and_the_guard_puts_it_back() {
        let rt = RealTime { priority: 10, cpu: None };
        let seen = std::thread::spawn(move || {
            let inside = rt.enter().map(|g| (current_policy(), g));
            match inside {
                Ok((inside, guard)) => {
                    drop(guard);
                    Ok((inside, current_policy()))
                }
                Err(e) => Err(e),
            }
        })
        .join()
        .unwrap();
        match seen {
            Ok((inside, after)) => {
                assert_eq!(inside, Ok((SCHED_FIFO, 10)));
                assert_eq!(after, Ok((0, 0)), "SCHED_OTHER after the guard");
            }
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains("SCHED_FIFO at priority 10 is not permitted") && e.contains("ulimit -r"), "{e}")
            }
        }
    }

    /// Linux's number of the policy.
    const SCHED_FIFO: i32 = 1;
}
