//! The pin that a refactor must hold: a fixed-seed 20k-step run of the default configuration
//! (the in-process twin, gait mode, 10k warm-up steps then 10k TD3 updates; candidate selection
//! off, as it writes none of these logs) gives byte-identical `episodes.csv`, `updates.csv` and
//! `tests.csv` to those recorded in `tests/data/pin/<cpu>/`. A change that must move a number
//! records them again and says why in its commit: `QUAID_PIN_RECORD=1 cargo test -p
//! quaid-lab --test pin_cli`.

use std::path::{Path, PathBuf};
use std::process::Command;

const FILES: [&str; 3] = ["episodes.csv", "updates.csv", "tests.csv"];

/// The matrix kernels round their sums by the CPU's vector width (gemm's dot products add
/// lanes): runs are identical bit for bit only between CPUs of one kind.
fn cpu_kind() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86_64-avx512";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return "x86_64-avx2";
        }
        return "x86_64";
    }
    #[allow(unreachable_code)]
    std::env::consts::ARCH
}

fn pins() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/pin")
}

/// The first line where `got` and `want` differ, shown.
fn first_difference(name: &str, got: &str, want: &str) -> String {
    let (g, w): (Vec<_>, Vec<_>) = (got.lines().collect(), want.lines().collect());
    match (0..g.len().max(w.len())).find(|&i| g.get(i) != w.get(i)) {
        Some(i) => format!("{name}: line {} differs (of {} / {} pinned):\n  run: {:?}\n  pin: {:?}", i + 1, g.len(), w.len(), g.get(i), w.get(i)),
        None => format!("{name}: same lines, other bytes"),
    }
}

#[test]
fn a_fixed_seed_run_of_the_default_configuration_gives_the_pinned_logs() {
    let out = std::env::temp_dir().join(format!("quaid-pin-{}", std::process::id()));
    std::fs::remove_dir_all(&out).ok();
    std::fs::create_dir_all(&out).unwrap();
    let config = out.join("pin.toml");
    std::fs::write(&config, "seed = 0\n[run]\nselection_rounds = 0\n").unwrap();
    let run = out.join("run");
    let status = Command::new(env!("CARGO_BIN_EXE_quaid")).args(["train", "--quiet", "--steps", "20000", "--config"]).arg(&config).arg("--out").arg(&run).status().unwrap();
    assert!(status.success());
    let logs: Vec<String> = FILES.iter().map(|f| std::fs::read_to_string(run.join(f)).unwrap()).collect();
    let here = pins().join(cpu_kind());
    if std::env::var_os("QUAID_PIN_RECORD").is_some() {
        std::fs::create_dir_all(&here).unwrap();
        for (f, text) in FILES.iter().zip(&logs) {
            std::fs::write(here.join(f), text).unwrap();
        }
        eprintln!("recorded the pin for {} in {}", cpu_kind(), here.display());
    } else if here.is_dir() {
        for (f, text) in FILES.iter().zip(&logs) {
            let pinned = std::fs::read_to_string(here.join(f)).unwrap();
            assert!(*text == pinned, "{}", first_difference(f, text, &pinned));
        }
    } else {
        // A CPU of another kind: what does not go through the networks' sums must still be the
        // pinned run's — the warm-up's episodes (random actions on the twin) to the last digit —
        // and the logs their shape. Say it, so that nobody takes it for the whole pin.
        let other = std::fs::read_dir(pins()).unwrap().map(|e| e.unwrap().path()).find(|p| p.join("episodes.csv").is_file()).expect("a pin recorded on some CPU");
        eprintln!("no pin recorded on a {} CPU: comparing the warm-up and the logs' shape with {}", cpu_kind(), other.display());
        let pinned: Vec<String> = FILES.iter().map(|f| std::fs::read_to_string(other.join(f)).unwrap()).collect();
        let warmup = |text: &str| -> Vec<String> {
            let ends = |l: &str| -> Option<u64> { Some(l.split(',').nth(2)?.parse::<u64>().ok()? + l.split(',').nth(3)?.parse::<u64>().ok()?) };
            text.lines().filter(|l| l.starts_with("train,") && ends(l).is_some_and(|e| e <= 10_000)).map(String::from).collect()
        };
        let (got, want) = (warmup(&logs[0]), warmup(&pinned[0]));
        assert!(got.len() >= 10, "{} warm-up episodes", got.len());
        assert_eq!(got, want, "the warm-up episodes differ from the pin");
        // After the warm-up the policy acts, so how many episodes there are is the CPU's too
        // (measured: 82 on an AVX2 CPU against the AVX-512 pin's 78); the updates' and the
        // tests' rows follow the step count alone.
        for (i, f) in FILES.iter().enumerate() {
            if *f != "episodes.csv" {
                assert_eq!(logs[i].lines().count(), pinned[i].lines().count(), "{f}: rows");
            }
            assert_eq!(logs[i].lines().next(), pinned[i].lines().next(), "{f}: header");
        }
    }
    std::fs::remove_dir_all(out).ok();
}
