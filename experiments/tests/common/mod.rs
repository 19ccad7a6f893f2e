//! Helpers shared by the command-line tests.

use std::path::Path;

/// table.csv of a results directory without the timing columns: what must
/// agree between runs of one study however they were split.
pub fn table_without_timings(dir: &Path) -> Vec<Vec<String>> {
    let mut r = csv::Reader::from_path(dir.join("table.csv")).unwrap();
    let headers = r.headers().unwrap().clone();
    let keep: Vec<usize> = headers
        .iter()
        .enumerate()
        .filter(|(_, h)| !h.contains("ms_per_iter"))
        .map(|(i, _)| i)
        .collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            keep.iter().map(|&i| rec[i].to_string()).collect()
        })
        .collect()
}
