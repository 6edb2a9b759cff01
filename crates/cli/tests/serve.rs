//! `opde serve` as a client sees it: the same document as `opde predict --json`, and every
//! fault answered without hurting the next good request (loopback only, bounded counts).

use std::io::{Read, Write};
use std::net::{Shutdown, TcpStream};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::{opde, scratch, stderr, stdout};

const TOKEN: &str = "a-test-token-of-24-chars";

/// A base64 encoder for the request bodies (standard alphabet, padded).
fn b64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for i in 0..4 {
            if i <= c.len() {
                out.push(A[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

struct Server {
    child: Child,
    addr: String,
}

impl Server {
    fn start(args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_opde"))
            .args(["serve", "--listen", "127.0.0.1:0"])
            .args(args)
            .stderr(Stdio::piped())
            .spawn()
            .expect("opde serve starts");
        let mut err = child.stderr.take().expect("stderr");
        let mut seen = Vec::new();
        let mut byte = [0u8; 1];
        // The first line names the bound address.
        while !seen.ends_with(b"\n") {
            assert_eq!(
                err.read(&mut byte).expect("reads"),
                1,
                "serve exited: {}",
                String::from_utf8_lossy(&seen)
            );
            seen.push(byte[0]);
        }
        let line = String::from_utf8_lossy(&seen).to_string();
        let addr = line
            .split("http://")
            .nth(1)
            .and_then(|s| s.split_whitespace().next())
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .to_string();
        // Keep draining the log so the service never blocks on a full pipe.
        std::thread::spawn(move || {
            let mut sink = Vec::new();
            let _ = err.read_to_end(&mut sink);
        });
        Self { child, addr }
    }

    /// One request on its own connection; `(status, body)`; `None` when the service closed the
    /// connection without an answer.
    fn send(&self, raw: &[u8]) -> Option<(u16, String)> {
        let mut s = TcpStream::connect(&self.addr).expect("connects");
        s.set_read_timeout(Some(Duration::from_secs(120)))
            .expect("timeout");
        s.write_all(raw).ok()?;
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        let text = String::from_utf8_lossy(&out).to_string();
        let status = text.split_whitespace().nth(1)?.parse().ok()?;
        let body = text
            .split_once("\r\n\r\n")
            .map_or(String::new(), |(_, b)| b.to_string());
        Some((status, body))
    }

    fn request(&self, method: &str, path: &str, body: &str, token: bool) -> (u16, String) {
        let auth = if token {
            format!("Authorization: Bearer {TOKEN}\r\n")
        } else {
            String::new()
        };
        let raw = format!(
            "{method} {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        );
        self.send(raw.as_bytes()).expect("an answer")
    }

    fn predict(&self, body: &str) -> (u16, String) {
        self.request("POST", "/v1/predict", body, true)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
    }
}

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("{e}: {text}"))
}

#[test]
fn serve_answers_what_predict_prints_and_every_fault_leaves_it_answering() {
    let root = scratch("serve");
    let data = root.join("data");
    let o = opde(&[
        "synth",
        "--scenes",
        "1",
        "--test-fraction",
        "1",
        "--camera",
        "small",
        "--instances",
        "6",
        "--seed",
        "4",
        "--out",
        data.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let scene = data.join("test/000000");
    let depth = scene.join("depth/000000.png");
    let camera = scene.join("scene_camera.json");
    let gt = json(&std::fs::read_to_string(scene.join("scene_gt.json")).expect("gt"));
    let poses = gt["0"].clone();
    let poses_file = root.join("poses.json");
    std::fs::write(&poses_file, poses.to_string()).expect("written");
    let token_file = root.join("token");
    std::fs::write(&token_file, format!("{TOKEN}\n")).expect("written");
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-2");
    let cli = opde(&[
        "predict",
        "--json",
        "--model",
        model.to_str().expect("utf-8"),
        "--cloud",
        depth.to_str().expect("utf-8"),
        "--intrinsics",
        camera.to_str().expect("utf-8"),
        "--poses",
        poses_file.to_str().expect("utf-8"),
    ]);
    assert!(cli.status.success(), "{}", stderr(&cli));
    let want = json(&stdout(&cli));

    let server = Server::start(&[
        "--model",
        model.to_str().expect("utf-8"),
        "--token-file",
        token_file.to_str().expect("utf-8"),
        "--read-timeout-s",
        "1",
        "--max-body-mib",
        "2",
    ]);
    let camera_json = json(&std::fs::read_to_string(&camera).expect("camera"))["0"].clone();
    let body_with = |poses: &serde_json::Value| {
        serde_json::json!({
            "model": "object-2",
            "cloud": {"format": "depth_png", "data_base64": b64(&std::fs::read(&depth).expect("png")),
                      "intrinsics": camera_json},
            "poses": poses,
        })
        .to_string()
    };
    let good = body_with(&poses);
    let one = body_with(&serde_json::json!([poses[0]]));
    let answers_good = |why: &str| {
        let (status, body) = server.predict(&one);
        assert_eq!(status, 200, "after {why}: {body}");
    };

    // The same document as opde predict --json, field by field (but the model's path).
    let (status, body) = server.predict(&good);
    assert_eq!(status, 200, "{body}");
    let got = json(&body);
    for key in ["object", "calibration", "scoring", "rule", "load_ms"] {
        assert_eq!(got[key], want[key], "{key}");
    }
    assert_eq!(got["poses"], want["poses"], "the poses' results differ");

    // Access: the token on every endpoint but /healthz.
    assert_eq!(server.request("GET", "/v1/models", "", false).0, 401);
    assert_eq!(server.request("GET", "/healthz", "", false).0, 200);
    let (status, models) = server.request("GET", "/v1/models", "", true);
    assert_eq!(status, 200);
    assert_eq!(json(&models)["models"][0]["name"], "object-2");

    // Faults, each followed by a good request.
    let faults: [(&str, String, &str); 6] = [
        ("malformed JSON", "{\"cloud\": ".into(), "the request body"),
        ("a body without cloud", "{\"poses\": []}".into(), "missing field `cloud`"),
        ("an unknown model", good.replacen("\"object-2\"", "\"object-9\"", 1), "no model named"),
        (
            "a non-orthonormal rotation",
            body_with(&serde_json::json!([{"cam_R_m2c": [2, 0, 0, 0, 1, 0, 0, 0, 1], "cam_t_m2c": [0, 0, 400]}])),
            "pose 0",
        ),
        (
            "a cloud in metres",
            serde_json::json!({"cloud": {"format": "ply", "data_base64": b64(b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0.4\n0.001 0 0.4\n0 0.001 0.4\n")},
                               "poses": poses}).to_string(),
            "metres",
        ),
        ("a bad base64 cloud", good.replacen("\"data_base64\":\"", "\"data_base64\":\"%%", 1), "base64"),
    ];
    for (why, body, says) in &faults {
        let (status, answer) = server.predict(body);
        assert_eq!(status, 400, "{why}: {answer}");
        assert!(
            json(&answer)["error"]
                .as_str()
                .is_some_and(|e| e.contains(says)),
            "{why}: {answer}"
        );
        answers_good(why);
    }
    // Over the 2 MiB limit: refused from the header, before the body is read.
    let big = format!(
        "POST /v1/predict HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\nContent-Length: {}\r\n\r\n",
        3 << 20
    );
    let (status, answer) = server.send(big.as_bytes()).expect("an answer");
    assert_eq!(status, 413, "{answer}");
    answers_good("a body over the limit");
    // A truncated body: the client stops sending and half-closes.
    {
        let mut s = TcpStream::connect(&server.addr).expect("connects");
        let head = format!(
            "POST /v1/predict HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\nContent-Length: 5000\r\n\r\n{{\"cloud\""
        );
        s.write_all(head.as_bytes()).expect("writes");
        s.shutdown(Shutdown::Write).expect("half-closes");
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
    }
    answers_good("a truncated body");
    // A client that trickles its header: cut off after the read timeout (1 s here).
    {
        let mut s = TcpStream::connect(&server.addr).expect("connects");
        s.set_read_timeout(Some(Duration::from_secs(10)))
            .expect("timeout");
        let started = Instant::now();
        let mut closed = false;
        for b in b"POST /v1/predict HTTP/1.1\r\nHost: x\r\n" {
            if s.write_all(&[*b]).is_err() {
                closed = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
            if started.elapsed() > Duration::from_secs(3) {
                break;
            }
        }
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        assert!(
            closed || started.elapsed() < Duration::from_secs(8),
            "the slow client was not cut off"
        );
    }
    answers_good("a slow client");
    // A client that disconnects mid-request: its work is cancelled and counted. 400 poses (a
    // few ms each) outlast the 300 ms before the client goes on any machine; 40 did not on a
    // quiet one (session 23's CI: all 40 answered before the disconnect, nothing to cancel).
    {
        let many: Vec<serde_json::Value> = (0..400)
            .map(|i| poses[i % poses.as_array().map_or(1, Vec::len)].clone())
            .collect();
        let body = body_with(&serde_json::Value::Array(many));
        let mut s = TcpStream::connect(&server.addr).expect("connects");
        let raw = format!(
            "POST /v1/predict HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {TOKEN}\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        );
        s.write_all(raw.as_bytes()).expect("writes");
        std::thread::sleep(Duration::from_millis(300));
        drop(s);
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (_, metrics) = server.request("GET", "/metrics", "", true);
        if metrics.contains("opde_cancelled_total 1") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the disconnect was not counted:\n{metrics}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    answers_good("a disconnect");
    // 10,000 bad requests in a row.
    for i in 0..10_000 {
        let (status, _) = server.request("POST", "/v1/predict", "{", true);
        assert_eq!(status, 400, "bad request {i}");
    }
    answers_good("10,000 bad requests");
    let (_, metrics) = server.request("GET", "/metrics", "", true);
    for line in [
        "opde_requests_total{status=\"400\"}",
        "opde_request_seconds_bucket",
        "opde_queue_depth",
        "opde_decisions_total{outcome=\"act\"}",
    ] {
        assert!(metrics.contains(line), "{line} missing:\n{metrics}");
    }

    // SIGTERM: exit 0 within 10 s.
    let mut server = server;
    let pid = server.child.id() as i32;
    // SAFETY: sending a signal to the child this test started.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let started = Instant::now();
    let status = loop {
        if let Some(s) = server.child.try_wait().expect("waits") {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "still running 10 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status:?}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn serve_refuses_a_bad_start_in_one_line() {
    let o = opde(&[
        "serve",
        "--model",
        "/nonexistent/model",
        "--listen",
        "127.0.0.1:0",
    ]);
    super::assert_one_line_error(&o, &["/nonexistent/model"]);
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/object-2");
    let m = model.to_str().expect("utf-8");
    let o = opde(&[
        "serve",
        "--model",
        m,
        "--model",
        m,
        "--listen",
        "127.0.0.1:0",
    ]);
    super::assert_one_line_error(&o, &["two model folders are named \"object-2\""]);
    let o = opde(&["serve", "--model", m, "--listen", "nowhere"]);
    super::assert_one_line_error(&o, &["--listen"]);
}
