//! Where and with what an episode ran: recorded in every `summary.json`, so
//! that a table merged from several machines says so.

use serde::{Deserialize, Serialize};

/// The build, machine and start time of one episode.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct Provenance {
    /// The mpcvs version (the crate's).
    pub mpcvs_version: String,
    /// The git revision the binary was built from; empty outside a checkout.
    pub git_revision: String,
    /// The host's name.
    pub host: String,
    /// The CPU model (`model name` of /proc/cpuinfo; empty where unknown).
    pub cpu_model: String,
    /// Threads of the pool the episode ran on (its estimators' parallelism).
    pub threads: usize,
    /// When the episode started, UTC, RFC 3339 (`2026-01-31T12:00:00Z`).
    pub started_utc: String,
}

impl Provenance {
    /// This process, now, on the current rayon pool.
    pub fn here_and_now() -> Self {
        Provenance {
            mpcvs_version: env!("CARGO_PKG_VERSION").to_string(),
            git_revision: env!("MPCVS_GIT_REVISION").to_string(),
            host: host_name(),
            cpu_model: cpu_model(),
            threads: rayon::current_num_threads(),
            started_utc: utc_now_rfc3339(),
        }
    }

    /// The machine as one label: `host (cpu model)`.
    pub fn machine(&self) -> String {
        match (self.host.is_empty(), self.cpu_model.is_empty()) {
            (true, true) => "unknown".into(),
            (false, true) => self.host.clone(),
            (true, false) => format!("unknown ({})", self.cpu_model),
            (false, false) => format!("{} ({})", self.host, self.cpu_model),
        }
    }
}

/// The host's name, empty where unknown.
pub(crate) fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .or_else(|| std::env::var("COMPUTERNAME").ok())
        .unwrap_or_default()
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_default()
}

fn utc_now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    rfc3339_from_unix(secs)
}

/// `secs` since 1970-01-01 as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian).
fn rfc3339_from_unix(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Days to a civil date (Howard Hinnant's algorithm, eras of 400 years).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unix_times_format_as_utc_dates() {
        assert_eq!(rfc3339_from_unix(0), "1970-01-01T00:00:00Z");
        // 2000-02-29 (a leap day in a century leap year) 12:34:56.
        assert_eq!(rfc3339_from_unix(951_827_696), "2000-02-29T12:34:56Z");
        assert_eq!(rfc3339_from_unix(1_798_761_599), "2026-12-31T23:59:59Z");
    }

    #[test]
    fn this_machine_is_described() {
        let p = Provenance::here_and_now();
        assert!(!p.mpcvs_version.is_empty());
        assert!(p.threads >= 1);
        assert_eq!(p.started_utc.len(), 20);
        assert!(!p.machine().is_empty());
    }
}
