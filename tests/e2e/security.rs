//! Security of the coordinator on real processes: the shared-secret token
//! (required when configured, by default on non-loopback addresses, never
//! logged) and TLS with a test certificate.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_granflux");
const TOKEN: &str = "s3cret-token-for-the-test-0123456789";

struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn run(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(BIN);
    c.args(args).env_remove("GRANFLUX_TOKEN");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("binary runs")
}

fn wait_for_file(path: &Path) -> String {
    let start = Instant::now();
    loop {
        if let Ok(s) = std::fs::read_to_string(path)
            && s.ends_with('\n')
        {
            return s.trim().to_string();
        }
        assert!(start.elapsed() < Duration::from_secs(30), "{} did not appear", path.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

const SWEEP: &str =
    "name = \"s\"\ntau = 2.0\nseeds = 1\nrelax = 0.0\n[[scan]]\nengine = \"md\"\nalpha = [0.9]\nn = [100]\n";

#[test]
fn token_is_required_checked_and_never_logged() {
    let dir = tempfile::tempdir().unwrap();
    let token_file = dir.path().join("token");
    std::fs::write(&token_file, format!("{TOKEN}\n")).unwrap();
    let addr = dir.path().join("addr");
    let log = std::fs::File::create(dir.path().join("coordinator.log")).unwrap();
    let _c = Proc(
        Command::new(BIN)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--data"])
            .arg(dir.path().join("data"))
            .arg("--address-file")
            .arg(&addr)
            .arg("--token-file")
            .arg(&token_file)
            .env("GRANFLUX_LOG", "debug")
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file(&addr);
    let sweep = dir.path().join("s.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let sweep_s = sweep.to_str().unwrap();
    let tf = token_file.to_str().unwrap();

    // No token, wrong token: UNAUTHENTICATED -> exit 2, nothing stored.
    let out = run(&["submit", sweep_s, "--coordinator", &url], &[]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("token"));
    let out = run(&["submit", sweep_s, "--coordinator", &url], &[("GRANFLUX_TOKEN", "wrong-token-wrong-token-wrong")]);
    assert_eq!(out.status.code(), Some(2));
    let out = run(&["status", "--coordinator", &url, "--json"], &[("GRANFLUX_TOKEN", TOKEN)]);
    assert!(out.status.success());
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "[]", "refused submissions must store nothing");
    // Cancel without the token changes nothing either.
    let out = run(&["cancel", "1", "--coordinator", &url], &[]);
    assert_eq!(out.status.code(), Some(2));

    // With the token (file or environment) everything works, workers too.
    let out = run(&["submit", sweep_s, "--coordinator", &url, "--token-file", tf], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // A worker without the token is refused at registration and exits 2.
    let unauth_worker = run(&["worker", "--coordinator", &url, "--slots", "1"], &[]);
    assert_eq!(unauth_worker.status.code(), Some(2), "{}", String::from_utf8_lossy(&unauth_worker.stderr));
    assert!(String::from_utf8_lossy(&unauth_worker.stderr).contains("refused"));
    let _w = Proc(
        Command::new(BIN)
            .args(["worker", "--coordinator", &url, "--slots", "1", "--token-file", tf])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let out = run(&["watch", "1", "--coordinator", &url, "--json"], &[("GRANFLUX_TOKEN", TOKEN)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let logged = std::fs::read_to_string(dir.path().join("coordinator.log")).unwrap();
    assert!(!logged.contains(TOKEN), "the token appeared in the coordinator's log");
}

#[test]
fn non_loopback_needs_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(&["coordinator", "--listen", "0.0.0.0:0", "--data", dir.path().to_str().unwrap()], &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs a token"));
}

#[test]
fn tls_with_a_test_certificate() {
    let dir = tempfile::tempdir().unwrap();
    let ck = rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
    let (cert, key) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    std::fs::write(&cert, ck.cert.pem()).unwrap();
    std::fs::write(&key, ck.signing_key.serialize_pem()).unwrap();
    let addr = dir.path().join("addr");
    let _c = Proc(
        Command::new(BIN)
            .args(["coordinator", "--listen", "127.0.0.1:0", "--data"])
            .arg(dir.path().join("data"))
            .arg("--address-file")
            .arg(&addr)
            .arg("--tls-cert")
            .arg(&cert)
            .arg("--tls-key")
            .arg(&key)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file(&addr);
    assert!(url.starts_with("https://127.0.0.1:"), "{url}");
    let url = url.replace("127.0.0.1", "localhost");
    let ca = cert.to_str().unwrap();
    let out = run(&["status", "--coordinator", &url, "--ca-cert", ca, "--json"], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = run(&["status", "--coordinator", &url], &[]);
    assert_eq!(out.status.code(), Some(2), "https without --ca-cert");
    // Plain HTTP to a TLS port fails.
    let plain = url.replace("https://", "http://");
    let out = run(&["status", "--coordinator", &plain], &[]);
    assert!(!out.status.success());
}

const WORKER_TOKEN: &str = "w0rker-token-for-the-test-0123456789";

/// The code of a direct gRPC call to `url` carrying `token`: a user call
/// (SubmitSweep, or CancelSweep with `cancel`) or a worker call
/// (RegisterWorker, or UploadChunks with `upload`).
fn grpc_code(url: &str, token: &str, call: &str) -> tonic::Code {
    use granflux_proto::auth::{BearerToken, Token};
    use granflux_proto::v1 as pb;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(url.to_string()).unwrap().connect().await.unwrap();
        let bearer = BearerToken::new(Some(&Token::new(token).unwrap()));
        let mut sweeps = pb::sweeps_client::SweepsClient::with_interceptor(channel.clone(), bearer.clone());
        let mut workers = pb::workers_client::WorkersClient::with_interceptor(channel, bearer);
        let result = match call {
            "submit" => sweeps
                .submit_sweep(pb::SubmitSweepRequest { toml: SWEEP.into(), source_name: "s".into(), force: false })
                .await
                .map(|_| ()),
            "cancel" => sweeps.cancel_sweep(pb::CancelSweepRequest { sweep_id: 1 }).await.map(|_| ()),
            "register" => workers
                .register_worker(pb::RegisterWorkerRequest { hostname: "h".into(), slots: 1, version: "v".into() })
                .await
                .map(|_| ()),
            "upload" => {
                let chunk = pb::Chunk { attempt_id: 1, seq: 0, ..Default::default() };
                workers.upload_chunks(tokio_stream::iter(vec![chunk])).await.map(|_| ())
            }
            other => panic!("unknown call {other}"),
        };
        result.err().map_or(tonic::Code::Ok, |s| s.code())
    })
}

/// With `--worker-token-file`, the worker token admits only the workers'
/// calls and the user token only the users': a worker token used to
/// submit or cancel, and a user token used to register or upload, get
/// PERMISSION_DENIED naming the token needed (the CLI exits 2 with it);
/// a worker given the worker token runs the sweep; neither token is logged.
#[test]
fn a_separate_worker_token_admits_only_worker_calls() {
    let dir = tempfile::tempdir().unwrap();
    let (token_file, worker_token_file) = (dir.path().join("token"), dir.path().join("worker-token"));
    std::fs::write(&token_file, format!("{TOKEN}\n")).unwrap();
    std::fs::write(&worker_token_file, format!("{WORKER_TOKEN}\n")).unwrap();
    let (tf, wtf) = (token_file.to_str().unwrap(), worker_token_file.to_str().unwrap());
    // A worker token without a user token, or equal to it, is refused.
    let data = dir.path().join("data");
    let data_s = data.to_str().unwrap();
    let out = run(&["coordinator", "--listen", "127.0.0.1:0", "--data", data_s, "--worker-token-file", wtf], &[]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("needs a user token"));
    let args = ["coordinator", "--listen", "127.0.0.1:0", "--data", data_s, "--token-file", tf];
    let out = run(&[&args[..], &["--worker-token-file", tf]].concat(), &[]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("must differ"));

    let addr = dir.path().join("addr");
    let log = std::fs::File::create(dir.path().join("coordinator.log")).unwrap();
    let _c = Proc(
        Command::new(BIN)
            .args(args)
            .args(["--worker-token-file", wtf, "--address-file"])
            .arg(&addr)
            .env("GRANFLUX_LOG", "debug")
            .env_remove("GRANFLUX_TOKEN")
            .env_remove("GRANFLUX_WORKER_TOKEN")
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap(),
    );
    let url = wait_for_file(&addr);
    let sweep = dir.path().join("s.toml");
    std::fs::write(&sweep, SWEEP).unwrap();
    let sweep_s = sweep.to_str().unwrap();

    // The worker token cannot submit, cancel or read: PERMISSION_DENIED,
    // exit 2, naming the user token; nothing is stored.
    assert_eq!(grpc_code(&url, WORKER_TOKEN, "submit"), tonic::Code::PermissionDenied);
    assert_eq!(grpc_code(&url, WORKER_TOKEN, "cancel"), tonic::Code::PermissionDenied);
    let out = run(&["submit", sweep_s, "--coordinator", &url], &[("GRANFLUX_TOKEN", WORKER_TOKEN)]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("this is the worker token") && said.contains("need the user token (--token-file"), "{said}");
    let out = run(&["status", "--coordinator", &url, "--json"], &[("GRANFLUX_TOKEN", TOKEN)]);
    assert!(
        out.status.success() && String::from_utf8_lossy(&out.stdout).trim() == "[]",
        "nothing stored: {}",
        String::from_utf8_lossy(&out.stdout)
    );

    // The user token cannot register or upload: PERMISSION_DENIED naming
    // the worker token; a worker given only the user token exits 2.
    assert_eq!(grpc_code(&url, TOKEN, "register"), tonic::Code::PermissionDenied);
    assert_eq!(grpc_code(&url, TOKEN, "upload"), tonic::Code::PermissionDenied);
    assert_eq!(grpc_code(&url, "a-stranger-token-0123456789", "upload"), tonic::Code::Unauthenticated);
    let out = run(&["worker", "--coordinator", &url, "--slots", "1", "--token-file", tf], &[]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--worker-token-file"));

    // Each token for its own calls: the user submits, a worker with the
    // worker token (file or environment) runs the sweep.
    let out = run(&["submit", sweep_s, "--coordinator", &url, "--token-file", tf], &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(grpc_code(&url, WORKER_TOKEN, "register"), tonic::Code::Ok);
    let _w = Proc(
        Command::new(BIN)
            .args(["worker", "--coordinator", &url, "--slots", "1", "--worker-token-file", wtf])
            .env_remove("GRANFLUX_TOKEN")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let out = run(&["watch", "1", "--coordinator", &url, "--json"], &[("GRANFLUX_TOKEN", TOKEN)]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = run(&["status", "1", "--coordinator", &url, "--json"], &[("GRANFLUX_TOKEN", TOKEN)]);
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((s["state"].as_str(), s["jobs_done"].as_u64()), (Some("done"), Some(1)), "{s}");
    // The worker token cannot cancel the finished sweep either.
    let out = run(&["cancel", "1", "--coordinator", &url], &[("GRANFLUX_TOKEN", WORKER_TOKEN)]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let logged = std::fs::read_to_string(dir.path().join("coordinator.log")).unwrap();
    assert!(!logged.contains(TOKEN) && !logged.contains(WORKER_TOKEN), "a token appeared in the coordinator's log");
}
