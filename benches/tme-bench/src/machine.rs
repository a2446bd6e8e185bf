//! What machine this is: CPU model and logical CPUs from /proc/cpuinfo, a few ISA flags.

pub struct Machine {
    pub cpu: String,
    /// `processor` entries in /proc/cpuinfo (0 if it could not be read).
    pub logical_cpus: usize,
    /// `std::thread::available_parallelism` (what this process may use).
    pub available: usize,
    /// Which of avx2, fma, avx512f the CPU reports.
    pub flags: Vec<&'static str>,
}

pub fn detect() -> Machine {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |line: &str, key: &str| -> Option<String> {
        let (k, v) = line.split_once(':')?;
        (k.trim() == key).then(|| v.trim().to_string())
    };
    let cpu = info
        .lines()
        .find_map(|l| field(l, "model name"))
        .unwrap_or_else(|| "unknown (no model name in /proc/cpuinfo)".to_string());
    let logical_cpus = info
        .lines()
        .filter(|l| field(l, "processor").is_some())
        .count();
    let cpu_flags: Vec<String> = info
        .lines()
        .find_map(|l| field(l, "flags"))
        .map(|f| f.split_whitespace().map(str::to_string).collect())
        .unwrap_or_default();
    let flags = ["avx2", "fma", "avx512f"]
        .into_iter()
        .filter(|f| cpu_flags.iter().any(|c| c == f))
        .collect();
    Machine {
        cpu,
        logical_cpus,
        available: std::thread::available_parallelism().map_or(0, |n| n.get()),
        flags,
    }
}
