//! Edges found by hand (issue 17), each on the real binary: long error
//! messages, huge sweep files, escape sequences in sweep names, the README's
//! TLS recipe, wrong schemes, workers that never connect, a coordinator that
//! cannot open its data directory, and `samples_received` after a restart.

use crate::common;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use common::{BIN, Proc, coordinator, coordinator_args, run, spawn, status, submit, wait_for_file, wait_until};

const LONG: Duration = Duration::from_secs(120);

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn sweep_named(name: &str) -> String {
    format!(
        "name = \"{name}\"\ntau = 2.0\nseeds = 1\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n"
    )
}

#[test]
fn an_error_message_too_long_for_a_header_is_cut_not_a_protocol_error() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    // The name is echoed in the error; 20,000 two-byte characters are 40 KB
    // (120 KB percent-encoded in the grpc-message header).
    let sweep = dir.path().join("long.toml");
    std::fs::write(&sweep, sweep_named(&"é".repeat(20_000))).unwrap();
    let out = run(&["submit", sweep.to_str().unwrap(), "--coordinator", &url]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("h2 protocol error"), "{err}");
    assert!(err.contains("name"), "{err}");
    assert!(err.contains("more bytes") && err.contains("left out"), "{err}");
    assert!(err.len() < 4096, "{} bytes", err.len());
}

#[test]
fn a_100_mb_sweep_file_is_refused_naming_its_size_and_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let sweep = dir.path().join("huge.toml");
    std::fs::File::create(&sweep).unwrap().set_len(100 << 20).unwrap();
    for args in [
        vec!["submit", sweep.to_str().unwrap(), "--coordinator", "http://127.0.0.1:9"],
        vec!["run", sweep.to_str().unwrap(), "--data", dir.path().join("d").to_str().unwrap()],
    ] {
        let out = run(&args);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("huge.toml") && err.contains("104857600 bytes"), "{err}");
        assert!(err.contains("limited to 1048576 bytes"), "{err}");
    }
}

#[test]
fn control_characters_in_a_sweep_name_are_escaped_on_the_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let _c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    // A terminal title change and a colour, in TOML escapes.
    let id = submit(dir.path(), &url, &sweep_named("\\u001b]0;owned\\u0007\\u001b[31mred"));
    for args in [vec!["status", &id, "--coordinator", &url], vec!["status", "--coordinator", &url]] {
        let out = run(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        for stream in [&out.stdout, &out.stderr] {
            assert!(!stream.iter().any(|b| *b == 0x1b || *b == 0x07), "{args:?}: raw control bytes printed");
        }
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("\\u{1b}]0;owned\\u{7}\\u{1b}[31mred"), "{text}");
    }
    let sweep = dir.path().join("again.toml");
    std::fs::write(&sweep, sweep_named("\\u001b[2Jcleared")).unwrap();
    let out = run(&["submit", sweep.to_str().unwrap(), "--coordinator", &url]);
    assert!(out.status.success());
    assert!(!out.stderr.contains(&0x1b), "submit printed the raw name");
}

/// The README's TLS recipe: its openssl command as written, in `dir`.
fn readme_certificate(dir: &Path) {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let start = readme.find("openssl req -x509").expect("the README has the TLS recipe");
    let mut command = String::new();
    for line in readme[start..].lines() {
        command.push_str(line.trim_end_matches('\\'));
        command.push(' ');
        if !line.ends_with('\\') {
            break;
        }
    }
    let token_line = readme.lines().find(|l| l.starts_with("head -c 32 /dev/urandom")).unwrap();
    for c in [command.as_str(), token_line] {
        let out = Command::new("sh").arg("-c").arg(c).current_dir(dir).output().unwrap();
        assert!(out.status.success(), "{c}: {}", stderr(&out));
    }
}

fn tls_coordinator(dir: &Path) -> (Proc, String) {
    let addr = dir.join("addr");
    let c = Proc(
        Command::new(BIN)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--tls-cert", "cert.pem", "--tls-key", "key.pem"])
            .args(["--token-file", "token", "--address-file", "addr", "--data", "data"])
            .current_dir(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let port = url.rsplit(':').next().unwrap().to_string();
    (c, port)
}

fn client(dir: &Path, args: &[&str]) -> Output {
    Command::new(BIN).args(args).current_dir(dir).env_remove("GRANFLUX_TOKEN").output().unwrap()
}

#[test]
fn the_readmes_tls_recipe_works_as_written_and_wrong_schemes_say_so() {
    let dir = tempfile::tempdir().unwrap();
    readme_certificate(dir.path());
    let (_c, port) = tls_coordinator(dir.path());
    let https = format!("https://localhost:{port}");
    let out =
        client(dir.path(), &["status", "--coordinator", &https, "--ca-cert", "cert.pem", "--token-file", "token"]);
    assert!(out.status.success(), "the README's status command over TLS: {}", stderr(&out));

    // http:// against the TLS coordinator.
    let http = format!("http://localhost:{port}");
    let out = client(dir.path(), &["status", "--coordinator", &http, "--token-file", "token"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("https://"), "{}", stderr(&out));

    // https:// against a plain coordinator.
    let plain = tempfile::tempdir().unwrap();
    let addr = plain.path().join("addr");
    let _p = coordinator(&plain.path().join("data"), "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let wrong = url.replace("http://127.0.0.1", "https://localhost");
    let out = client(dir.path(), &["status", "--coordinator", &wrong, "--ca-cert", "cert.pem"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("http://"), "{}", stderr(&out));
}

#[test]
fn a_worker_that_never_connects_exits_non_zero_with_the_cause() {
    let dir = tempfile::tempdir().unwrap();
    // Nothing listening: a port just freed.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let url = format!("http://127.0.0.1:{port}");
    let out = run(&["worker", "--coordinator", &url, "--idle-timeout", "1"]);
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("never reached the coordinator") && err.to_lowercase().contains("refused"), "{err}");
    assert!(!err.contains("serve TLS"), "no scheme hint for a refused connection: {err}");

    // A TLS coordinator, and a CA that did not sign its certificate.
    readme_certificate(dir.path());
    let (_c, port) = tls_coordinator(dir.path());
    let other = tempfile::tempdir().unwrap();
    readme_certificate(other.path());
    let ca = other.path().join("cert.pem");
    let https = format!("https://localhost:{port}");
    let out = Command::new(BIN)
        .args(["worker", "--coordinator", &https, "--ca-cert", ca.to_str().unwrap()])
        .args(["--token-file", "token", "--idle-timeout", "1"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("never reached the coordinator") && err.contains("certificate"), "{err}");
    assert!(err.contains("--ca-cert must name the CA"), "{err}");

    // Plain HTTP/2 to the TLS port: the cause and the hint on the scheme;
    // a refused connection (above) has no such hint.
    let plain = format!("http://localhost:{port}");
    let out = Command::new(BIN)
        .args(["worker", "--coordinator", &plain, "--token-file", "token", "--idle-timeout", "1"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("never reached the coordinator"), "{err}");
    assert!(err.contains("does the coordinator serve TLS? then use https:// with --ca-cert"), "{err}");
}

#[test]
fn a_coordinator_that_cannot_open_its_data_directory_never_announces_itself() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    // Run files but no database: refused (RELIABILITY.md, lost database).
    std::fs::create_dir_all(data.join("runs/sweep-1")).unwrap();
    std::fs::write(data.join("runs/sweep-1/job-1.parquet"), b"x").unwrap();
    let addr = dir.path().join("addr");
    let out = run(&coordinator_args(&data, "127.0.0.1:0", &addr));
    assert!(!out.status.success());
    assert!(stderr(&out).contains("run files are stored"), "{}", stderr(&out));
    assert!(!String::from_utf8_lossy(&out.stdout).contains("listening"), "announced before opening the database");
    assert!(!addr.exists(), "wrote its address file before opening the database");

    // An address file in a directory that does not exist is a usage error
    // found before anything listens (it failed after "listening", exit 1).
    for flag in ["--address-file", "--http-address-file"] {
        let missing = dir.path().join("no-such-dir/addr");
        let fresh = dir.path().join("fresh");
        let out = run(&[
            "coordinator",
            "--listen",
            "127.0.0.1:0",
            "--data",
            fresh.to_str().unwrap(),
            "--http",
            "127.0.0.1:0",
            flag,
            missing.to_str().unwrap(),
        ]);
        assert_eq!(out.status.code(), Some(2), "{flag}: {}", stderr(&out));
        assert!(stderr(&out).contains(&format!("{flag} {}: no such directory", missing.display())), "{}", stderr(&out));
        assert!(!String::from_utf8_lossy(&out.stdout).contains("listening"), "{flag}: announced");
        assert!(!stderr(&out).contains("dashboard on"), "{flag}: the dashboard announced");
    }
}

#[test]
fn samples_received_counts_the_checkpointed_samples_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let addr = dir.path().join("addr");
    let mut c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    // One job of 6000 samples; a checkpoint with every 256-sample chunk.
    let id = submit(
        dir.path(),
        &url,
        "name = \"r\"\ntau = 600.0\nseeds = 1\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.8]\nn = [1000]\n",
    );
    let w = spawn(&[
        "worker",
        "--coordinator",
        &url,
        "--slots",
        "1",
        "--chunk-samples",
        "256",
        "--checkpoint-interval",
        "0",
    ]);
    wait_until(&url, &id, "chunks", LONG, |s| s["samples_received"].as_u64().unwrap_or(0) >= 2048);
    c.kill9();
    drop(w);
    let mut c = coordinator(&data, "127.0.0.1:0", &addr);
    let url = wait_for_file(&addr, Duration::from_secs(30));
    let s = status(&url, &id).unwrap();
    let kept = s["samples_received"].as_u64().unwrap();
    assert!((256..6000).contains(&kept), "the checkpointed samples count after the restart: {s}");
    let _w = spawn(&["worker", "--coordinator", &url, "--slots", "1"]);
    let s = wait_until(&url, &id, "the sweep", LONG, |s| s["state"] != "running");
    assert_eq!(s["state"], "done", "{s}");
    assert_eq!(s["samples_received"], 6000, "every sample counted once: {s}");
    c.kill9();
}

/// A certificate or key that cannot serve TLS (not PEM, no key in the key
/// file, a key of another certificate, no certificate) is refused before
/// anything listens: exit 2 naming both files, no "listening" and no
/// address file (tonic loads them only to serve).
#[test]
fn a_tls_key_or_certificate_that_cannot_serve_is_refused_before_listening() {
    let dir = tempfile::tempdir().unwrap();
    readme_certificate(dir.path());
    // A second pair: its key is not the first certificate's.
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    readme_certificate(&other);
    std::fs::write(dir.path().join("garbage.pem"), "not a key\n").unwrap();
    std::fs::write(dir.path().join("empty.pem"), "").unwrap();
    let other_key = other.join("key.pem");
    for (cert, key) in [
        ("cert.pem", "garbage.pem"),
        ("cert.pem", "cert.pem"),
        ("cert.pem", other_key.to_str().unwrap()),
        ("empty.pem", "key.pem"),
    ] {
        let addr = dir.path().join("addr");
        let out = Command::new(BIN)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--tls-cert", cert, "--tls-key", key])
            .args(["--token-file", "token", "--address-file", "addr", "--data", "data"])
            .current_dir(dir.path())
            .output()
            .unwrap();
        let err = stderr(&out);
        let what = format!("--tls-cert {cert} --tls-key {key}");
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        assert!(err.contains(&what) && err.contains("TLS certificate and key"), "{what}: {err}");
        assert!(!String::from_utf8_lossy(&out.stdout).contains("listening"), "{what}: announced");
        assert!(!addr.exists(), "{what}: wrote its address file");
    }
    // The good pair still serves.
    let (_c, port) = tls_coordinator(dir.path());
    assert!(!port.is_empty());
}
