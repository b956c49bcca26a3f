//! The supervisor's decisions, as pure functions of what it knows: when a process that
//! ended is started again (restart policy, backoff, `max_restarts`), when a silent process
//! counts as stalled and what then, and which processes may start (`after`). The
//! supervision loop acts on them (spawn, kill, print); nothing here does I/O or reads a
//! clock.

use std::time::Duration;

use serde::Deserialize;

/// When a process that ended (or stalled) is started again.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    #[default]
    Never,
    /// After a non-zero exit, a signal, or a stall.
    OnFailure,
    /// Also after a clean exit.
    Always,
}

impl RestartPolicy {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Never => "never",
            Self::OnFailure => "on-failure",
            Self::Always => "always",
        }
    }
}

/// The restart limits of one process and its graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Restarts {
    pub policy: RestartPolicy,
    /// Restarts in a row, each after a run shorter than `stable_after`, before giving up.
    pub max_in_a_row: u32,
    /// Delay before the first restart of a row; doubled for each further one, at most
    /// `backoff_max`.
    pub backoff_initial: Duration,
    pub backoff_max: Duration,
    /// A run at least this long starts the row over.
    pub stable_after: Duration,
    /// When the process ends for good, the graph stops.
    pub critical: bool,
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ended {
    /// A non-zero exit, a signal, or killed by the supervisor for a stall.
    pub failed: bool,
    /// How long it ran.
    pub ran: Duration,
}

/// What to do about a process that ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AfterExit {
    /// Start it again after `delay`; `in_a_row` is the restart's number in the row.
    Restart { delay: Duration, in_a_row: u32 },
    /// Not again: its policy does not restart it (`exhausted` false) or the row reached
    /// `max_in_a_row` (true). `stop_graph` when it is critical.
    GiveUp { exhausted: bool, stop_graph: bool },
}

/// The decision after a process ended, given the restarts so far in the current row
/// (`in_a_row`). Exponential backoff: backoff_initial * 2^k, at most backoff_max.
pub fn after_exit(r: &Restarts, in_a_row: u32, ended: Ended) -> AfterExit {
    let restart = match r.policy {
        RestartPolicy::Never => false,
        RestartPolicy::OnFailure => ended.failed,
        RestartPolicy::Always => true,
    };
    let in_a_row = if ended.ran >= r.stable_after {
        0
    } else {
        in_a_row
    };
    if restart && in_a_row < r.max_in_a_row {
        let delay = r
            .backoff_initial
            .saturating_mul(1u32 << in_a_row.min(20))
            .min(r.backoff_max);
        return AfterExit::Restart {
            delay,
            in_a_row: in_a_row + 1,
        };
    }
    AfterExit::GiveUp {
        exhausted: restart,
        stop_graph: r.critical,
    }
}

/// How long a process may stay silent: `stall_limit` after a heartbeat was seen,
/// `startup_timeout` before its first one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Silence {
    pub stall_limit: Duration,
    pub startup_timeout: Duration,
}

/// What to do about a process found stalled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OnStall {
    /// Kill it; it is then reaped as failed and restarted by [`after_exit`].
    Replace,
    /// Leave it (restart never) and report it; `stop_graph` when it is critical.
    Report { stop_graph: bool },
}

/// Whether a process silent for `silent` is stalled (`Some(allowed)`, the limit it broke)
/// and, if so, what to do about it.
pub fn stalled(
    s: &Silence,
    silent: Duration,
    heartbeat_seen: bool,
    r: &Restarts,
) -> Option<(Duration, OnStall)> {
    let allowed = if heartbeat_seen {
        s.stall_limit
    } else {
        s.startup_timeout
    };
    if silent <= allowed {
        return None;
    }
    let action = if r.policy == RestartPolicy::Never {
        OnStall::Report {
            stop_graph: r.critical,
        }
    } else {
        OnStall::Replace
    };
    Some((allowed, action))
}

/// Of processes in graph order, with the indices of the processes each must wait for
/// (`after`), whether each has started and whether each has sent its first heartbeat: the
/// ones to start now (not started, every `after` heartbeat seen).
pub fn ready_to_start(after: &[Vec<usize>], started: &[bool], up: &[bool]) -> Vec<usize> {
    (0..after.len())
        .filter(|&i| !started[i] && after[i].iter().all(|&d| up[d]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn restarts(policy: RestartPolicy) -> Restarts {
        Restarts {
            policy,
            max_in_a_row: 3,
            backoff_initial: ms(20),
            backoff_max: ms(50),
            stable_after: Duration::from_secs(10),
            critical: false,
        }
    }

    const FAILED_QUICKLY: Ended = Ended {
        failed: true,
        ran: Duration::from_millis(100),
    };

    #[test]
    fn backoff_doubles_up_to_its_maximum_then_gives_up() {
        let r = restarts(RestartPolicy::OnFailure);
        let mut row = 0;
        let mut delays = Vec::new();
        loop {
            match after_exit(&r, row, FAILED_QUICKLY) {
                AfterExit::Restart { delay, in_a_row } => {
                    delays.push(delay);
                    row = in_a_row;
                }
                AfterExit::GiveUp {
                    exhausted,
                    stop_graph,
                } => {
                    assert!(exhausted && !stop_graph);
                    break;
                }
            }
        }
        assert_eq!(delays, [ms(20), ms(40), ms(50)]);
    }

    #[test]
    fn a_long_run_starts_the_row_over() {
        let r = restarts(RestartPolicy::OnFailure);
        let long = Ended {
            failed: true,
            ran: Duration::from_secs(10),
        };
        assert_eq!(
            after_exit(&r, 3, long),
            AfterExit::Restart {
                delay: ms(20),
                in_a_row: 1
            }
        );
        assert!(matches!(
            after_exit(&r, 3, FAILED_QUICKLY),
            AfterExit::GiveUp {
                exhausted: true,
                ..
            }
        ));
    }

    #[test]
    fn policies_decide_which_endings_restart() {
        let clean = Ended {
            failed: false,
            ran: ms(5),
        };
        let give_up = AfterExit::GiveUp {
            exhausted: false,
            stop_graph: false,
        };
        assert_eq!(
            after_exit(&restarts(RestartPolicy::OnFailure), 0, clean),
            give_up
        );
        assert!(matches!(
            after_exit(&restarts(RestartPolicy::Always), 0, clean),
            AfterExit::Restart { .. }
        ));
        assert_eq!(
            after_exit(&restarts(RestartPolicy::Never), 0, FAILED_QUICKLY),
            give_up
        );
        let critical = Restarts {
            critical: true,
            ..restarts(RestartPolicy::Never)
        };
        assert_eq!(
            after_exit(&critical, 0, FAILED_QUICKLY),
            AfterExit::GiveUp {
                exhausted: false,
                stop_graph: true
            }
        );
    }

    #[test]
    fn stalls_are_judged_against_startup_or_heartbeat_limits() {
        let s = Silence {
            stall_limit: ms(500),
            startup_timeout: ms(10_000),
        };
        let r = restarts(RestartPolicy::OnFailure);
        assert_eq!(stalled(&s, ms(500), true, &r), None);
        assert_eq!(
            stalled(&s, ms(501), true, &r),
            Some((ms(500), OnStall::Replace))
        );
        // Before the first heartbeat only the start-up timeout counts.
        assert_eq!(stalled(&s, ms(5_000), false, &r), None);
        assert_eq!(
            stalled(&s, ms(10_001), false, &r),
            Some((ms(10_000), OnStall::Replace))
        );
        let never_critical = Restarts {
            critical: true,
            ..restarts(RestartPolicy::Never)
        };
        assert_eq!(
            stalled(&s, ms(600), true, &never_critical),
            Some((ms(500), OnStall::Report { stop_graph: true }))
        );
    }

    #[test]
    fn after_holds_a_process_until_its_dependencies_are_up() {
        // 0 and 1 free, 2 after 0, 3 after 1 and 2.
        let after = vec![vec![], vec![], vec![0], vec![1, 2]];
        let mut started = vec![false; 4];
        let mut up = vec![false; 4];
        assert_eq!(ready_to_start(&after, &started, &up), [0, 1]);
        started[0] = true;
        started[1] = true;
        assert!(ready_to_start(&after, &started, &up).is_empty());
        up[0] = true;
        assert_eq!(ready_to_start(&after, &started, &up), [2]);
        started[2] = true;
        up[1] = true;
        assert!(ready_to_start(&after, &started, &up).is_empty());
        up[2] = true;
        assert_eq!(ready_to_start(&after, &started, &up), [3]);
    }
}
