//! `obm serve` as a child process, killed with SIGKILL in the middle of a stream: after a restart every
//! acknowledged observation is there and the memory ends bit-equal to an uninterrupted run's.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};

use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};
use serde_json::{Value, json};

/// Starts `obm serve` on a free port; returns the child and its base URL (read from its banner).
fn serve(data: &Path) -> (Child, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_obm"))
        .args(["serve", "--addr", "127.0.0.1:0", "--no-recordings", "--data-dir", data.to_str().unwrap()])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let banner = lines.next().expect("a banner").unwrap();
    let url =
        banner.split_whitespace().find(|w| w.starts_with("http://")).expect("the address in the banner").to_string();
    // Keep draining stderr so that the child never blocks on a full pipe.
    std::thread::spawn(move || for _ in lines {});
    (child, url)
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
fn kill_9_loses_no_acknowledged_observation() {
    let dir = std::env::temp_dir().join(format!("obm-serve-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ep = household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 4, 0).episode;
    let obs: Vec<Value> = ep.steps.iter().map(|s| serde_json::to_value(&s.obs).unwrap()).collect();
    let a = agent();

    // The uninterrupted run.
    let (mut child, base) = serve(&dir.join("straight"));
    let id =
        post(&a, &format!("{base}/v1/sessions"), &json!({ "house": ep.house }))["id"].as_str().unwrap().to_string();
    for o in &obs {
        post(&a, &format!("{base}/v1/sessions/{id}/observations"), o);
    }
    let expected = get(&a, &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"));
    child.kill().unwrap();
    child.wait().unwrap();

    // Killed after 25 acknowledged observations, with the 26th in flight.
    let (mut child, base) = serve(&dir.join("killed"));
    let id =
        post(&a, &format!("{base}/v1/sessions"), &json!({ "house": ep.house }))["id"].as_str().unwrap().to_string();
    let url = format!("{base}/v1/sessions/{id}/observations");
    for o in &obs[..25] {
        post(&a, &url, o);
    }
    let in_flight = {
        let (url, o) = (url.clone(), obs[25].clone());
        std::thread::spawn(move || agent().post(&url).send_json(&o).is_ok())
    };
    std::thread::sleep(std::time::Duration::from_millis(1));
    child.kill().unwrap(); // SIGKILL: no shutdown, no flush
    child.wait().unwrap();
    let acknowledged_26th = in_flight.join().unwrap();

    let (mut child, base) = serve(&dir.join("killed"));
    let now = get(&a, &format!("{base}/v1/sessions/{id}/objects"));
    let kept = now["steps"].as_u64().unwrap() as usize;
    assert!(kept == 25 || kept == 26, "25 acknowledged observations, the 26th maybe; found {kept}");
    assert!(!acknowledged_26th || kept == 26, "the 26th was acknowledged, so it must be there");
    for o in &obs[kept..] {
        post(&a, &format!("{base}/v1/sessions/{id}/observations"), o);
    }
    let after = get(&a, &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"));
    assert_eq!(after["objects"], expected["objects"], "the same memory, to the bit");
    assert_eq!(after["steps"], expected["steps"]);
    child.kill().unwrap();
    child.wait().unwrap();
}
