//! `obm serve` as a child process, killed in the middle of a stream: with SIGKILL between two
//! answers, and by its test hook right after it logged an observation and before it answered. After a
//! restart every logged observation is there and the memory ends bit-equal to an uninterrupted run's.
//! And `obm load` against such a child.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};
use serde_json::{Value, json};

/// `obm serve` on a free port with `extra` arguments, killed however the test ends; its base URL is
/// read from its banner.
fn serve(data: &Path, extra: &[&str]) -> (Server, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_obm"))
        .args(["serve", "--addr", "127.0.0.1:0", "--no-recordings", "--data-dir", data.to_str().unwrap()])
        .args(extra)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let banner = lines.next().expect("a banner").unwrap();
    let url =
        banner.split_whitespace().find(|w| w.starts_with("http://")).expect("the address in the banner").to_string();
    // Keep draining stderr so that the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    (Server(child), url)
}

/// A child server that is killed however the test ends (an assertion that fails included).
struct Server(Child);

impl Server {
    /// SIGKILL: no shutdown, no flush.
    fn kill_9(mut self) {
        self.0.kill().unwrap();
        self.0.wait().unwrap();
    }

    /// Waits for the child to end by itself; whether it succeeded.
    fn wait(mut self) -> bool {
        self.0.wait().unwrap().success()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder().http_status_as_error(true).build().into()
}

fn post(a: &ureq::Agent, url: &str, body: &Value) -> Value {
    a.post(url).send_json(body).unwrap().body_mut().read_json().unwrap()
}

fn get(a: &ureq::Agent, url: &str) -> Value {
    a.get(url).call().unwrap().body_mut().read_json().unwrap()
}

#[test]
fn a_killed_server_keeps_every_logged_observation_and_ends_bit_equal() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let ep = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 4, 0).episode;
    let obs: Vec<Value> = ep.steps.iter().map(|s| serde_json::to_value(&s.obs).unwrap()).collect();
    assert!(obs.len() > 26, "the episode is long enough to be cut twice");
    let a = agent();

    // The uninterrupted run.
    let (server, base) = serve(&dir.join("straight"), &[]);
    let id =
        post(&a, &format!("{base}/v1/sessions"), &json!({ "house": ep.house }))["id"].as_str().unwrap().to_string();
    for o in &obs {
        post(&a, &format!("{base}/v1/sessions/{id}/observations"), o);
    }
    let expected = get(&a, &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"));
    server.kill_9();

    // SIGKILL after 10 acknowledged observations: the 10 are there.
    let data = dir.join("killed");
    let (server, base) = serve(&data, &[]);
    let id =
        post(&a, &format!("{base}/v1/sessions"), &json!({ "house": ep.house }))["id"].as_str().unwrap().to_string();
    for o in &obs[..10] {
        post(&a, &format!("{base}/v1/sessions/{id}/observations"), o);
    }
    server.kill_9();
    let (server, base) = serve(&data, &["--abort-after-logging", "26"]);
    assert_eq!(get(&a, &format!("{base}/v1/sessions/{id}/objects"))["steps"], 10);

    // Aborted right after the log took the 26th, before its answer: the client saw no answer, and
    // the observation is in the log all the same.
    let url = format!("{base}/v1/sessions/{id}/observations");
    for o in &obs[10..25] {
        post(&a, &url, o);
    }
    assert!(a.post(&url).send_json(&obs[25]).is_err(), "the 26th is never answered");
    assert!(!server.wait(), "the server aborted");
    let (_server, base) = serve(&data, &[]);
    assert_eq!(get(&a, &format!("{base}/v1/sessions/{id}/objects"))["steps"], 26);
    for o in &obs[26..] {
        post(&a, &format!("{base}/v1/sessions/{id}/observations"), o);
    }
    let after = get(&a, &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"));
    assert_eq!(after["objects"], expected["objects"], "the same memory, to the bit");
    assert_eq!(after["steps"], expected["steps"]);
}

/// `obm load` against a child server: both schedules answer every request and report what they did;
/// what a load generator must not do is refused before anything is sent.
#[test]
fn the_load_generator_runs_closed_and_open_loop_and_refuses_what_it_must() {
    let tmp = tempfile::tempdir().unwrap();
    let (_server, base) = serve(tmp.path(), &[]);
    let load = |extra: &[&str]| {
        let mut args = vec!["load", "--addr", &base, "--sessions", "3", "--observations", "7"];
        args.extend_from_slice(extra);
        Command::new(env!("CARGO_BIN_EXE_obm")).args(&args).output().unwrap()
    };
    for (extra, mode) in [(&[][..], "closed loop"), (&["--rate", "300"][..], "open loop at 300 observations/s")] {
        let out = load(extra);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
        assert!(stdout.contains(&format!("(1 per request, {mode}): 21 observations in")), "{stdout}");
        assert!(stdout.contains("p99") && stdout.contains("(21 requests)"), "{stdout}");
    }
    // Open loop at 300/s over 3 sessions: 7 requests each, 10 ms apart per session, so at least 60 ms.
    let out = load(&["--rate", "300"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let seconds: f64 = stdout.split(" observations in ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(seconds >= 0.06, "{stdout}");
    // The server stepped every one of the three runs' observations.
    let metrics = agent().get(&format!("{base}/metrics")).call().unwrap().body_mut().read_to_string().unwrap();
    assert!(metrics.contains("obm_observation_steps_total 63"), "{metrics}");
    for (args, message) in [
        (&["--addr", &base, "--rate", "0"][..], "--rate must be a positive number"),
        (&["--addr", &base, "--sessions", "0"][..], "must be positive"),
        (&["--addr", "http://10.0.0.1:8080"][..], "only targets loopback addresses"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_obm")).arg("load").args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(message), "{args:?}: {stderr}");
    }
}
