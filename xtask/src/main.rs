//! `cargo xtask`: build orchestration for bodycap.
//!
//! - `cargo xtask run [FLAGS…]` builds the web app and the bridge, then runs
//!   `bodycap serve FLAGS…` (default: <http://127.0.0.1:8080>, synthetic source).
//! - `cargo xtask test` runs every test: native unit and integration tests,
//!   the solver's tests compiled to wasm in headless Chromium, and the
//!   browser end-to-end tests.
//! - `cargo xtask build` builds the web app into `target/dist` only.
//! - `cargo xtask lint` checks formatting and runs clippy natively and for wasm.
//! - `cargo xtask fuzz [--seconds N] [--jobs J] [TARGET…]` runs the fuzz
//!   targets (`tests/fuzz.rs`) for N seconds each, J at a time.
//!
//! Each installs what it lacks where it can (the wasm32 target through rustup;
//! Chromium, chromedriver and libclang through apt-get when running as root)
//! and otherwise stops with the exact command to run. The JS glue is made by
//! the `wasm-bindgen-cli-support` library, so nothing is downloaded at build
//! time.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};

const WASM_TARGET: &str = "wasm32-unknown-unknown";
/// Must equal the `wasm-bindgen` version in the workspace (a mismatch fails
/// with a schema-version error).
const WASM_BINDGEN_VERSION: &str = "0.2.130";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// The Khronos glTF validator, from npm.
const GLTF_VALIDATOR_VERSION: &str = "2.0.0-dev.3.10";
const CHROMIUM: &str = "/usr/bin/chromium";
/// The longest each test step may run, building included (several times
/// what a fresh two-core machine takes: a slow machine must not be taken
/// for a hang).
const NATIVE_TESTS_LIMIT: Duration = Duration::from_hours(1);
const WASM_TESTS_LIMIT: Duration = Duration::from_mins(20);
const BROWSER_TESTS_LIMIT: Duration = Duration::from_mins(30);

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args_os().skip(1);
    let task = args
        .next()
        .and_then(|arg| arg.into_string().ok())
        .unwrap_or_default();
    let rest: Vec<OsString> = args.collect();
    let xtask = Xtask::new()?;
    match task.as_str() {
        "run" => xtask.run(&rest),
        "test" => xtask.test(),
        "build" => xtask.build_web().map(|_| ()),
        "lint" => xtask.lint(),
        "bench-detect" => xtask.bench_against_references(&ReferenceBench::DETECT),
        "bench-calibrate" => xtask.bench_against_references(&ReferenceBench::CALIBRATE),
        "fuzz" => xtask.fuzz(&rest),
        _ => {
            eprintln!(
                "usage: cargo xtask <task>\n\n\
                 tasks:\n  \
                 run [FLAGS…]  build the app and bridge, serve at http://127.0.0.1:8080\n                \
                 (FLAGS go to `bodycap serve`, e.g. --port 9000 --source synthetic --fps 25)\n  \
                 test          run every test (native, wasm in Chromium, browser end-to-end)\n  \
                 build         build the web app into target/dist\n  \
                 lint          rustfmt check and clippy (native and wasm)\n  \
                 bench-detect  detection benchmark, then OpenCV on the same frames\n  \
                 bench-calibrate  calibration benchmark, then scipy and Ceres (pycolmap) on the same problems\n  \
                 fuzz [--seconds N] [--jobs J] [TARGET…]  every fuzz target (or those named), N s each (60), J at a time (1)"
            );
            if task.is_empty() || task == "help" || task == "--help" {
                Ok(())
            } else {
                bail!("unknown task {task:?}")
            }
        }
    }
}

struct Xtask {
    root: PathBuf,
    cargo: OsString,
}

impl Xtask {
    fn new() -> anyhow::Result<Self> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .context("xtask lives one level below the workspace root")?
            .to_owned();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        Ok(Self { root, cargo })
    }

    fn cargo(&self) -> Command {
        let mut command = Command::new(&self.cargo);
        command.current_dir(&self.root);
        command
    }

    /// `cargo <subcommand> --release` (everything is built, tested and
    /// linted in release, as CI does).
    fn cargo_release(&self, subcommand: &str) -> Command {
        let mut command = self.cargo();
        command.args([subcommand, "--release"]);
        command
    }

    fn dist_dir(&self) -> PathBuf {
        self.root.join("target/dist")
    }

    fn run(&self, flags: &[OsString]) -> anyhow::Result<()> {
        ensure_wasm_target(&self.root)?;
        ensure_system_packages(&[SystemPackage::LIBCLANG])?;
        let dist = self.build_web()?;
        step("building the bridge (release)");
        run(self
            .cargo_release("build")
            .args(["--package", "bridge", "--bin", "bodycap"]))?;
        let bodycap = self.root.join("target/release/bodycap");
        let mut command = Command::new(&bodycap);
        command.current_dir(&self.root).arg("serve");
        if !flags
            .iter()
            .any(|flag| flag.to_str().is_some_and(|f| f.starts_with("--web-dir")))
        {
            command.arg("--web-dir").arg(&dist);
        }
        command.args(flags);
        step(&format!("starting {}", bodycap.display()));
        run(&mut command)
    }

    fn test(&self) -> anyhow::Result<()> {
        let started = Instant::now();
        ensure_wasm_target(&self.root)?;
        ensure_system_packages(&[
            SystemPackage::CHROMIUM,
            SystemPackage::CHROMEDRIVER,
            SystemPackage::LIBCLANG,
            SystemPackage::FFMPEG,
        ])?;
        let runner = self.ensure_wasm_bindgen_test_runner()?;
        let dist = self.build_web()?;

        step("native unit and integration tests");
        let bvh_check = self.root.join("target/bvh-check");
        run_within(
            self.cargo_release("test")
                .args(["--workspace", "--exclude", "web"])
                .env("BODYCAP_BVH_CHECK_DIR", &bvh_check),
            NATIVE_TESTS_LIMIT,
        )?;

        step("the fitted BVH through an independent reader (PyPI bvhio)");
        let python = self.python_env(&["bvhio"])?;
        run(Command::new(&python)
            .arg(self.root.join("tests/bvh_independent.py"))
            .arg(&bvh_check))?;

        self.check_gltf(&bvh_check)?;

        step("solver tests compiled to wasm, in headless Chromium");
        run_within(
            self.cargo_release("test")
                .args(["--package", "solver", "--target", WASM_TARGET])
                .env("CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER", &runner)
                .env("CHROMEDRIVER", CHROMEDRIVER)
                .env("WASM_BINDGEN_TEST_TIMEOUT", "300"),
            WASM_TESTS_LIMIT,
        )?;

        step("browser end-to-end tests (WebGPU and WebGL2)");
        run_within(
            self.cargo_release("test")
                .args(["--package", "bodycap-tests", "--test", "browser"])
                .args(["--", "--ignored", "--test-threads=1", "--nocapture"])
                .env("BODYCAP_WEB_DIR", &dist)
                .env("CHROMEDRIVER", CHROMEDRIVER)
                .env("CHROMIUM", CHROMIUM),
            BROWSER_TESTS_LIMIT,
        )?;

        step(&format!(
            "all tests passed in {:.0} s",
            started.elapsed().as_secs_f64()
        ));
        Ok(())
    }

    /// The fuzz targets of `tests/fuzz.rs`, `--jobs` at a time (default 1),
    /// each for `--seconds` (bolero's random engine; the counts are printed).
    fn fuzz(&self, args: &[OsString]) -> anyhow::Result<()> {
        let (mut seconds, mut jobs): (u64, u64) = (60, 1);
        let mut targets = Vec::new();
        let mut args = args.iter().filter_map(|a| a.to_str());
        while let Some(arg) = args.next() {
            if arg == "--seconds" || arg == "--jobs" {
                let value = args
                    .next()
                    .and_then(|v| v.parse().ok())
                    .filter(|&v| v > 0)
                    .with_context(|| format!("{arg} takes a whole number above 0"))?;
                if arg == "--seconds" {
                    seconds = value;
                } else {
                    jobs = value;
                }
            } else {
                targets.push(arg.to_owned());
            }
        }
        ensure_system_packages(&[SystemPackage::LIBCLANG])?;
        step(&format!(
            "fuzz targets{}, {seconds} s each, {jobs} at a time",
            if targets.is_empty() {
                String::new()
            } else {
                format!(" {}", targets.join(", "))
            }
        ));
        run(self
            .cargo_release("test")
            .args([
                "--package",
                "bodycap-tests",
                "--test",
                "fuzz",
                "--",
                "--nocapture",
            ])
            .arg(format!("--test-threads={jobs}"))
            .args(&targets)
            .env("BOLERO_RANDOM_TEST_TIME_MS", (seconds * 1000).to_string()))
    }

    fn lint(&self) -> anyhow::Result<()> {
        ensure_wasm_target(&self.root)?;
        step("rustfmt");
        run(self.cargo().args(["fmt", "--all", "--", "--check"]))?;
        step("clippy (native)");
        run(self.cargo_release("clippy").args([
            "--workspace",
            "--exclude",
            "web",
            "--all-targets",
            "--",
            "-D",
            "warnings",
        ]))?;
        step("clippy (wasm)");
        run(self.cargo_release("clippy").args([
            "--package",
            "web",
            "--package",
            "solver",
            "--target",
            WASM_TARGET,
            "--",
            "-D",
            "warnings",
        ]))?;
        Ok(())
    }

    /// A solver benchmark, then the reference implementations on the inputs
    /// it wrote, so that the ratios are measured in one run.
    fn bench_against_references(&self, bench: &ReferenceBench) -> anyhow::Result<()> {
        let inputs = self.root.join(bench.inputs_dir);
        step(bench.criterion_step);
        run(self
            .cargo()
            .args(["bench", "--package", "solver", "--bench", bench.name])
            .env(bench.inputs_variable, &inputs))?;
        let python = self.python_env(bench.packages)?;
        step(bench.reference_step);
        run(Command::new(&python)
            .arg(self.root.join(bench.reference_script))
            .arg(&inputs)
            .envs(bench.reference_env.iter().copied()))
    }

    /// The benchmarks' Python environment under `target/`, with `packages`
    /// installed (once each).
    /// The fitted glTF through the Khronos validator (npm `gltf-validator`)
    /// and, where Blender can be installed, Blender's importer.
    fn check_gltf(&self, check_dir: &Path) -> anyhow::Result<()> {
        step("the fitted glTF through the Khronos validator (npm gltf-validator)");
        ensure_system_packages(&[SystemPackage::NODE])?;
        let tools = self.root.join("target/tools/gltf-validator");
        let modules = tools.join("node_modules");
        if !modules.join("gltf-validator/package.json").is_file() {
            std::fs::create_dir_all(&tools)?;
            run(Command::new("npm")
                .current_dir(&tools)
                .args(["install", "--no-audit", "--no-fund", "--silent"])
                .arg(format!("gltf-validator@{GLTF_VALIDATOR_VERSION}")))?;
        }
        run(Command::new("node")
            .arg(self.root.join("tests/gltf_validate.mjs"))
            .arg(check_dir)
            .env("GLTF_VALIDATOR_DIR", &modules))?;
        step("the fitted glTF imported by Blender (headless)");
        if let Err(error) = ensure_system_packages(&[SystemPackage::BLENDER]) {
            step(&format!(
                "Blender cannot be installed here, import not checked: {error}"
            ));
            return Ok(());
        }
        run(Command::new("blender")
            .args([
                "-b",
                "--factory-startup",
                "--python-exit-code",
                "1",
                "--python",
            ])
            .arg(self.root.join("tests/gltf_blender.py"))
            .arg("--")
            .arg(check_dir))
    }

    fn python_env(&self, packages: &[&str]) -> anyhow::Result<PathBuf> {
        let venv = self.root.join("target/opencv-venv");
        let python = venv.join("bin/python");
        if !python.is_file() {
            step("a Python environment for the reference benchmarks (once)");
            run(Command::new("python3").arg("-m").arg("venv").arg(&venv))?;
        }
        let missing: Vec<&str> = packages
            .iter()
            .copied()
            .filter(|package| {
                let module = match *package {
                    "opencv-python-headless" => "cv2",
                    other => other,
                };
                !Command::new(&python)
                    .args(["-c", &format!("import {module}")])
                    .stderr(std::process::Stdio::null())
                    .status()
                    .is_ok_and(|s| s.success())
            })
            .collect();
        if !missing.is_empty() {
            step(&format!("pip install {}", missing.join(" ")));
            run(Command::new(&python)
                .args(["-m", "pip", "install", "--quiet"])
                .args(&missing))?;
        }
        Ok(python)
    }

    /// Builds the web app into `target/dist` (`index.html`, `worker.js`,
    /// `paint_worker.js`, `pkg/web.js`, `pkg/web_bg.wasm`) and returns that directory.
    fn build_web(&self) -> anyhow::Result<PathBuf> {
        ensure_wasm_target(&self.root)?;
        step("building the web app (wasm, release)");
        run(self
            .cargo_release("build")
            .args(["--package", "web", "--target", WASM_TARGET]))?;
        let wasm = self
            .root
            .join("target")
            .join(WASM_TARGET)
            .join("release/web.wasm");
        let dist = self.dist_dir();
        let pkg = dist.join("pkg");
        std::fs::create_dir_all(&pkg)
            .with_context(|| format!("cannot create {}", pkg.display()))?;
        wasm_bindgen_cli_support::Bindgen::new()
            .input_path(&wasm)
            .web(true)?
            .typescript(false)
            .omit_default_module_path(false)
            .generate(&pkg)
            .with_context(|| format!("wasm-bindgen failed on {}", wasm.display()))?;
        for page in ["index.html", "worker.js", "paint_worker.js"] {
            std::fs::copy(self.root.join(page), dist.join(page))
                .with_context(|| format!("cannot copy {page} into target/dist"))?;
        }
        let (raw, gzipped) = sizes(&pkg.join("web_bg.wasm"))?;
        println!(
            "web app: {} (wasm {:.2} MB, {:.2} MB gzipped)",
            dist.display(),
            raw as f64 / 1e6,
            gzipped as f64 / 1e6
        );
        Ok(dist)
    }

    /// `wasm-bindgen-test-runner` of the pinned version, built once into
    /// `target/tools` (about 3 minutes the first time).
    fn ensure_wasm_bindgen_test_runner(&self) -> anyhow::Result<PathBuf> {
        let tools = self.root.join("target/tools");
        let runner = tools.join("bin/wasm-bindgen-test-runner");
        let installed = Command::new(&runner)
            .arg("--version")
            .output()
            .ok()
            .is_some_and(|out| String::from_utf8_lossy(&out.stdout).contains(WASM_BINDGEN_VERSION));
        if !installed {
            step(&format!(
                "building wasm-bindgen-test-runner {WASM_BINDGEN_VERSION} (once)"
            ));
            run(self
                .cargo()
                .args(["install", "wasm-bindgen-cli", "--version"])
                .args([
                    format!("={WASM_BINDGEN_VERSION}").as_str(),
                    "--root",
                    tools.to_str().context("target path is not UTF-8")?,
                ]))?;
        }
        Ok(runner)
    }
}

/// Size of a file in bytes, raw and gzipped at the default level (what a web
/// server with compression sends).
fn sizes(path: &Path) -> anyhow::Result<(usize, usize)> {
    use std::io::Write as _;
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut encoder = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    encoder.write_all(&bytes)?;
    Ok((bytes.len(), encoder.finish()?.len()))
}

fn step(message: &str) {
    println!("\n==> {message}");
}

fn run(command: &mut Command) -> anyhow::Result<()> {
    let status = command
        .status()
        .with_context(|| format!("cannot start {}", command.get_program().display()))?;
    if !status.success() {
        bail!("{command:?} failed ({status})");
    }
    Ok(())
}

/// [`run`], stopped (with everything it started) once it has run for
/// `limit`: a hanging test fails the run with its step named, rather than
/// holding CI until its own time-out.
fn run_within(command: &mut Command, limit: Duration) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut child = command
        .spawn()
        .with_context(|| format!("cannot start {}", command.get_program().display()))?;
    loop {
        if let Some(status) = child.try_wait()? {
            if !status.success() {
                bail!("{command:?} failed ({status})");
            }
            return Ok(());
        }
        if started.elapsed() > limit {
            // The test binaries and browsers cargo started, then cargo.
            let mut doomed = descendants(child.id());
            doomed.push(child.id());
            for pid in doomed {
                let _ = Command::new("kill")
                    .args(["-KILL", &pid.to_string()])
                    .status();
            }
            let _ = child.wait();
            bail!(
                "{command:?} was stopped after {} min: a test hangs (the one reported above \
                 as running for over 60 seconds)",
                limit.as_secs() / 60
            );
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Every process below `root`, from `/proc` (none where it cannot be read).
fn descendants(root: u32) -> Vec<u32> {
    let parents: Vec<(u32, u32)> = std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|entry| {
            let pid: u32 = entry.file_name().to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(entry.path().join("stat")).ok()?;
            // `pid (name) state ppid …`; the name may hold spaces and parens.
            let after_name = &stat[stat.rfind(')')? + 1..];
            let parent = after_name.split_whitespace().nth(1)?.parse().ok()?;
            Some((pid, parent))
        })
        .collect();
    let mut found = vec![root];
    let mut index = 0;
    while index < found.len() {
        let parent = found[index];
        found.extend(
            parents
                .iter()
                .filter(|&&(_, p)| p == parent)
                .map(|&(pid, _)| pid),
        );
        index += 1;
    }
    found.remove(0);
    found
}

fn ensure_wasm_target(root: &Path) -> anyhow::Result<()> {
    let sysroot = Command::new("rustc")
        .current_dir(root)
        .args(["--print", "sysroot"])
        .output()
        .context("cannot run rustc")?;
    let sysroot = PathBuf::from(String::from_utf8_lossy(&sysroot.stdout).trim());
    if sysroot.join("lib/rustlib").join(WASM_TARGET).is_dir() {
        return Ok(());
    }
    step(&format!("installing the {WASM_TARGET} target"));
    let added = Command::new("rustup")
        .current_dir(root)
        .args(["target", "add", WASM_TARGET])
        .status()
        .is_ok_and(|status| status.success());
    if !added {
        bail!(
            "the {WASM_TARGET} target is missing and rustup could not add it; run:\n    \
             rustup target add {WASM_TARGET}"
        );
    }
    Ok(())
}

/// A criterion benchmark of `solver` that writes its inputs for the
/// reference implementations, and the Python script that runs them.
struct ReferenceBench {
    /// The benchmark (`solver/benches/NAME.rs`).
    name: &'static str,
    criterion_step: &'static str,
    /// Where the benchmark writes its inputs (below the root), and the
    /// environment variable that tells it.
    inputs_dir: &'static str,
    inputs_variable: &'static str,
    /// The Python packages the references need.
    packages: &'static [&'static str],
    reference_step: &'static str,
    /// The references' script (below the root), given the inputs' folder.
    reference_script: &'static str,
    reference_env: &'static [(&'static str, &'static str)],
}

impl ReferenceBench {
    /// The detection benchmark, then OpenCV (one thread) on the same frames.
    const DETECT: Self = Self {
        name: "detect",
        criterion_step: "criterion: solver detection benchmark",
        inputs_dir: "target/bench-frames",
        inputs_variable: "BODYCAP_BENCH_FRAMES",
        packages: &["opencv-python-headless", "numpy"],
        reference_step: "OpenCV on the same frames (one thread)",
        reference_script: "solver/benches/opencv_detect.py",
        reference_env: &[],
    };
    /// The calibration benchmark, then the same bundle problems through
    /// scipy and Ceres (pycolmap).
    const CALIBRATE: Self = Self {
        name: "calibrate",
        criterion_step: "criterion: solver calibration benchmark",
        inputs_dir: "target/bench-bundle",
        inputs_variable: "BODYCAP_BENCH_BUNDLE",
        packages: &["scipy", "pycolmap", "numpy"],
        reference_step: "scipy least_squares and Ceres (pycolmap) on the same problems (one thread)",
        reference_script: "solver/benches/bundle_reference.py",
        reference_env: &[("OMP_NUM_THREADS", "1")],
    };
}

/// A Debian package (or several, space-separated) the tasks need, and how to tell it is there.
struct SystemPackage {
    name: &'static str,
    present: fn() -> bool,
}

impl SystemPackage {
    const CHROMIUM: Self = Self {
        name: "chromium",
        present: || Path::new(CHROMIUM).is_file(),
    };
    const CHROMEDRIVER: Self = Self {
        name: "chromium-driver",
        present: || Path::new(CHROMEDRIVER).is_file(),
    };
    /// For the browser test that opens videos: it encodes them.
    const FFMPEG: Self = Self {
        name: "ffmpeg",
        present: || Path::new("/usr/bin/ffmpeg").is_file(),
    };
    /// For the Khronos glTF validator.
    const NODE: Self = Self {
        name: "nodejs npm",
        present: || Path::new("/usr/bin/node").is_file() && Path::new("/usr/bin/npm").is_file(),
    };
    /// Blender and the `NumPy` its glTF importer needs.
    const BLENDER: Self = Self {
        name: "blender python3-numpy",
        present: || {
            Path::new("/usr/bin/blender").is_file()
                && Path::new("/usr/lib/python3/dist-packages/numpy").is_dir()
        },
    };
    /// For the `v4l` crate's bindings to `<linux/videodev2.h>` (bindgen).
    /// Only `libclang.so…` or `libclang-N….so…` will do: `libclang-cpp`,
    /// which other packages bring, is not the C library bindgen loads.
    const LIBCLANG: Self = Self {
        name: "libclang-dev",
        present: || {
            Command::new("ldconfig")
                .arg("-p")
                .output()
                .is_ok_and(|out| {
                    String::from_utf8_lossy(&out.stdout)
                        .lines()
                        .filter_map(|line| line.split_whitespace().next())
                        .any(is_libclang)
                })
        },
    };
}

/// Whether a shared library's name is the C libclang bindgen loads
/// (`libclang.so.1`, `libclang-14.so.1`), not `libclang-cpp.so.14`.
fn is_libclang(library: &str) -> bool {
    library.starts_with("libclang.so")
        || library
            .strip_prefix("libclang-")
            .is_some_and(|rest| rest.starts_with(|c: char| c.is_ascii_digit()))
}

fn ensure_system_packages(packages: &[SystemPackage]) -> anyhow::Result<()> {
    let missing: Vec<&str> = packages
        .iter()
        .filter(|package| !(package.present)())
        .map(|package| package.name)
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    let list = missing.join(" ");
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|out| String::from_utf8_lossy(&out.stdout).trim() == "0");
    if !is_root {
        bail!(
            "missing system packages; run:\n    sudo apt-get update && sudo apt-get install -y {list}"
        );
    }
    step(&format!("installing {list} with apt-get"));
    run(Command::new("apt-get").args(["update", "-qq"]))?;
    run(Command::new("apt-get")
        .args(["install", "-y", "-qq"])
        // A package entry may name several Debian packages.
        .args(missing.iter().flat_map(|names| names.split(' ')))
        .env("DEBIAN_FRONTEND", "noninteractive"))?;
    if let Some(package) = packages.iter().find(|package| !(package.present)()) {
        bail!(
            "apt-get installed {list}, but {} is still missing",
            package.name
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::is_libclang;

    #[test]
    fn only_the_c_libclang_counts_as_libclang() {
        assert!(is_libclang("libclang.so.1"));
        assert!(is_libclang("libclang-14.so.1"));
        assert!(is_libclang("libclang-16.0.6.so"));
        assert!(!is_libclang("libclang-cpp.so.14"));
        assert!(!is_libclang("libclangBasic.so"));
    }
}
