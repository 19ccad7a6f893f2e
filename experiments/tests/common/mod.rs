//! Helpers shared by the command-line tests.

use std::path::Path;

/// The CSV file `path`, its header row first, without the columns whose
/// header `drop` picks.
pub fn csv_without_columns(path: &Path, drop: impl Fn(&str) -> bool) -> Vec<Vec<String>> {
    let mut r = csv::Reader::from_path(path).unwrap();
    let headers = r.headers().unwrap().clone();
    let keep: Vec<usize> = headers
        .iter()
        .enumerate()
        .filter(|(_, h)| !drop(h))
        .map(|(i, _)| i)
        .collect();
    let row = |rec: &csv::StringRecord| keep.iter().map(|&i| rec[i].to_string()).collect();
    std::iter::once(row(&headers))
        .chain(r.records().map(|rec| row(&rec.unwrap())))
        .collect()
}

/// table.csv of a results directory without the timing columns: what must
/// agree between runs of one study however they were split.
#[allow(dead_code)] // not every test binary that shares this module uses it
pub fn table_without_timings(dir: &Path) -> Vec<Vec<String>> {
    csv_without_columns(&dir.join("table.csv"), |h| h.contains("ms_per_iter"))
}
