//! A real HTTP client against a server on an ephemeral loopback port: the walk-through, every bad
//! input, restart recovery, token enforcement, and concurrent sessions against sequential ones.

use obm_server::routes::StepView;
use obm_server::{RunningServer, ServerConfig};
use obm_world::Observation;
use obm_world::episode::{Episode, Split};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use serde_json::{Value, json};

/// A directory for one test's server, removed when the test ends (pass or fail).
fn scratch(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new().prefix(&format!("obm-server-test-{name}-")).tempdir().unwrap()
}

fn start(dir: &std::path::Path, token: Option<&str>) -> RunningServer {
    RunningServer::start(config(dir, token)).unwrap()
}

fn config(dir: &std::path::Path, token: Option<&str>) -> ServerConfig {
    let mut config = ServerConfig::new("127.0.0.1:0".parse().unwrap(), dir.join("data"));
    config.recordings = Some(dir.join("recordings"));
    config.token = token.map(String::from);
    config
}

fn agent() -> ureq::Agent {
    ureq::Agent::config_builder().http_status_as_error(false).build().into()
}

/// (status, JSON body) of a request.
fn call(agent: &ureq::Agent, method: &str, url: &str, body: Option<&str>) -> (u16, Value) {
    let response = match (method, body) {
        ("GET", _) => agent.get(url).call(),
        ("DELETE", _) => agent.delete(url).call(),
        ("POST", Some(b)) => agent.post(url).content_type("application/json").send(b),
        _ => unreachable!(),
    }
    .unwrap();
    let status = response.status().as_u16();
    let text = response.into_body().read_to_string().unwrap();
    (status, if text.is_empty() { Value::Null } else { serde_json::from_str(&text).unwrap_or(Value::String(text)) })
}

fn episode(index: u64) -> Episode {
    household::generate(&HouseholdConfig::new(Configuration::A), Split::Test, 2, index).episode
}

fn create(agent: &ureq::Agent, base: &str, ep: &Episode) -> String {
    let body = json!({ "house": ep.house, "config": "A" }).to_string();
    let (status, v) = call(agent, "POST", &format!("{base}/v1/sessions"), Some(&body));
    assert_eq!(status, 201, "{v}");
    v["id"].as_str().unwrap().to_string()
}

fn observe(agent: &ureq::Agent, base: &str, id: &str, obs: &[Observation]) -> Vec<StepView> {
    let body = serde_json::to_string(obs).unwrap();
    let (status, v) = call(agent, "POST", &format!("{base}/v1/sessions/{id}/observations"), Some(&body));
    assert_eq!(status, 200, "{v}");
    serde_json::from_value(v["steps"].clone()).unwrap()
}

fn objects(agent: &ureq::Agent, base: &str, id: &str) -> Value {
    let (status, v) = call(agent, "GET", &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"), None);
    assert_eq!(status, 200, "{v}");
    v["objects"].clone()
}

#[test]
fn the_walk_through_works_end_to_end() {
    let tmp = scratch("walk");
    let dir = tmp.path();
    let server = start(dir, None);
    let base = server.url();
    let a = agent();
    assert_eq!(call(&a, "GET", &format!("{base}/healthz"), None).1["status"], "ok");

    // A session on the default house, from an empty body.
    let (status, v) = call(&a, "POST", &format!("{base}/v1/sessions"), Some("{}"));
    assert_eq!(status, 201, "{v}");
    assert_eq!(v["id"].as_str().unwrap().len(), 32, "128 random bits");

    let ep = episode(0);
    let id = create(&a, &base, &ep);
    let obs: Vec<Observation> = ep.steps.iter().map(|s| s.obs.clone()).collect();
    let first = observe(&a, &base, &id, &obs[..1]);
    assert_eq!(first.len(), 1);
    assert_eq!(first[0].hypotheses.len(), 10);
    let conf: f64 = first[0].hypotheses.iter().map(|h| h.confidence).sum();
    assert!((conf - 1.0).abs() < 1e-5);
    let rest = observe(&a, &base, &id, &obs[1..]);
    assert_eq!(rest.len(), obs.len() - 1);
    assert_eq!(rest.last().unwrap().step, obs.len() as u64 - 1);

    let objs = objects(&a, &base, &id);
    assert_eq!(objs.as_array().unwrap().len(), 10);
    assert!(objs[0]["position"].is_array() && objs[0]["confidence"].as_f64() >= objs[1]["confidence"].as_f64());

    let (status, plan) = call(&a, "GET", &format!("{base}/v1/sessions/{id}/fetch?class=plant"), None);
    assert_eq!(status, 200, "{plan}");
    assert_eq!(plan["class"], "plant");
    let visits = plan["visits"].as_array().unwrap();
    let search = plan["search"].as_array().cloned().unwrap_or_default();
    assert!(visits.len() + search.len() <= 10, "ten looks at most: {plan}");
    // The search looks at the tables no visit goes to, each once.
    let visited: Vec<&serde_json::Value> = visits.iter().map(|v| &v["table"]).collect();
    let searched: Vec<&serde_json::Value> = search.iter().map(|l| &l["table"]).collect();
    assert!(searched.iter().all(|t| !visited.contains(t)), "{plan}");
    assert_eq!(searched.iter().collect::<std::collections::HashSet<_>>().len(), searched.len(), "{plan}");
    assert!(visits.len() == 10 || visited.len() + searched.len() >= 8, "eight tables, all looked at: {plan}");
    // Its way on the floor ends at the last searched table's middle.
    if let Some(last) = search.last() {
        let way = plan["search_path"].as_array().expect("a search has its way");
        let end = way.last().unwrap();
        for axis in 0..2 {
            assert!((end[axis].as_f64().unwrap() - last["position"][axis].as_f64().unwrap()).abs() < 1e-9, "{plan}");
        }
    }

    let rec = a.get(&format!("{base}/v1/sessions/{id}/recording")).call().unwrap();
    assert_eq!(rec.status().as_u16(), 200);
    let bytes = rec.into_body().with_config().limit(64 << 20).read_to_vec().unwrap();
    let manifests = rerun::external::re_log_encoding::RawRrdManifest::from_rrd_bytes(&bytes).unwrap();
    assert!(
        !manifests.is_empty(),
        "the recording so far comes finalised, with its footer ({} bytes, ends {:?})",
        bytes.len(),
        &bytes[bytes.len().saturating_sub(40)..]
    );
    let stores =
        rerun::ChunkStore::from_rrd_reader(&rerun::ChunkStoreConfig::default(), &mut bytes.as_slice()).unwrap();
    let store = stores.values().find(|s| s.id().kind() == rerun::StoreKind::Recording).unwrap();
    let entities: Vec<String> = store.all_entities_sorted().iter().map(|e| e.to_string()).collect();
    assert!(entities.iter().any(|e| e == "/world/slots") && entities.iter().any(|e| e == "/plans/fetch/plant"));

    let (status, metrics) = call(&a, "GET", &format!("{base}/metrics"), None);
    assert_eq!(status, 200);
    let text = metrics.as_str().unwrap();
    assert!(text.contains("obm_observation_steps_total 50"), "{text}");
    assert!(text.contains("obm_http_request_duration_seconds_bucket"));
    // The two observation requests, each timed in the phases of its work.
    for phase in ["step", "log", "record"] {
        let line = format!("obm_phase_duration_seconds_count{{phase=\"{phase}\"}} 2");
        assert!(text.contains(&line), "{line} in {text}");
    }

    assert_eq!(call(&a, "DELETE", &format!("{base}/v1/sessions/{id}"), None).0, 204);
    assert_eq!(call(&a, "GET", &format!("{base}/v1/sessions/{id}/objects"), None).0, 404);
    server.stop().unwrap();
}

/// A server in `dir` with one session of episode 1 that has taken its first 20 observations.
struct Twenty {
    server: RunningServer,
    ep: Episode,
    id: String,
    obs: Vec<Observation>,
    /// The session's objects after them.
    before: Value,
}

fn twenty_steps_in(dir: &std::path::Path, a: &ureq::Agent) -> Twenty {
    let server = start(dir, None);
    let ep = episode(1);
    let id = create(a, &server.url(), &ep);
    let obs: Vec<Observation> = ep.steps.iter().map(|s| s.obs.clone()).collect();
    observe(a, &server.url(), &id, &obs[..20]);
    let before = objects(a, &server.url(), &id);
    Twenty { server, ep, id, obs, before }
}

#[test]
fn bad_input_gets_its_status_and_changes_nothing() {
    let tmp = scratch("bad");
    let a = agent();
    let Twenty { server, id, obs, before, .. } = twenty_steps_in(tmp.path(), &a);
    let base = server.url();
    let detection = obs.iter().find(|o| !o.is_empty()).unwrap().clone();
    let last_t = obs[19].t();

    let with = |f: &dyn Fn(&mut Value)| {
        let mut v = serde_json::to_value(&detection).unwrap();
        v["t"] = json!(last_t + 1);
        f(&mut v);
        v.to_string()
    };
    let many_points = with(&|v| v["points"] = json!(vec![[0.0, 0.0, 0.01]; 4097]));
    let cases: Vec<(String, u16, &str)> = vec![
        ("{\"t\": 1,".into(), 400, "malformed_json"),
        (with(&|v| v["table"] = json!("three")), 422, "invalid_observation"),
        (with(&|_| {}).replacen("\"offset\":[", "\"offset\":[1e999,", 1), 400, "malformed_json"),
        ("{\"t\": 99, \"table\": 0, \"offset\": [NaN, 0]}".into(), 400, "malformed_json"),
        (with(&|v| v["table"] = json!(42)), 422, "unknown_table"),
        (with(&|v| v["offset"] = json!([2.0, 0.0])), 422, "offset_off_table"),
        (many_points, 422, "too_many_points"),
        (with(&|v| v["class"] = json!("sofa")), 422, "invalid_observation"),
        (with(&|v| v["t"] = json!(0)), 409, "time_went_backwards"),
        (format!("[{}, {}]", with(&|_| {}), with(&|v| v["table"] = json!(42))), 422, "unknown_table"),
        ("[]".into(), 422, "empty_batch"),
        (format!("{{\"t\": {}, \"pad\": \"{}\"}}", last_t + 1, "x".repeat(1 << 20)), 413, "too_large"),
    ];
    for (body, status, code) in &cases {
        let (got, v) = call(&a, "POST", &format!("{base}/v1/sessions/{id}/observations"), Some(body));
        assert_eq!(
            (got, v["error"]["code"].as_str().unwrap_or("")),
            (*status, *code),
            "{}: {v}",
            &body[..body.len().min(80)]
        );
        assert!(v["error"]["message"].as_str().is_some_and(|m| !m.is_empty()));
        assert_eq!(objects(&a, &base, &id), before, "{code} changed the memory");
    }
    let (status, v) = call(&a, "POST", &format!("{base}/v1/sessions/0000/observations"), Some(&with(&|_| {})));
    assert_eq!((status, v["error"]["code"].as_str().unwrap()), (404, "not_found"));
    let (status, v) = call(&a, "GET", &format!("{base}/v1/sessions/{id}/fetch?class=sofa"), None);
    assert_eq!((status, v["error"]["code"].as_str().unwrap()), (422, "unknown_class"));
    let (status, _) = call(&a, "POST", &format!("{base}/v1/sessions"), Some("{\"model\": \"kalman\"}"));
    assert_eq!(status, 422);

    // The batch with one bad observation was refused whole: the next good one is step 20.
    let next = observe(&a, &base, &id, &obs[20..21]);
    assert_eq!(next[0].step, 20);
    server.stop().unwrap();
}

/// The refusals the bad-observation test does not reach: every one names its code, and neither the
/// session's memory nor the set of sessions changes, in memory or (the rejected requests never
/// reached the log) after a restart.
#[test]
fn every_other_refusal_names_its_code_and_changes_nothing_even_after_a_restart() {
    let tmp = scratch("codes");
    let dir = tmp.path();
    let a = agent();
    let Twenty { server, ep, id, obs, before } = twenty_steps_in(dir, &a);
    let base = server.url();
    let sessions = |base: &str| call(&a, "GET", &format!("{base}/healthz"), None).1["sessions"].clone();
    assert_eq!(sessions(&base), 1);
    let next_t = obs[19].t() + 1;
    let detection = serde_json::to_value(obs.iter().find(|o| !o.is_empty()).unwrap()).unwrap();
    let without_points = {
        let mut v = detection.clone();
        v["t"] = json!(next_t);
        v.as_object_mut().unwrap().remove("points");
        v.to_string()
    };
    let table = serde_json::to_value(&ep.house.as_ref().unwrap().tables[0]).unwrap();
    let house_of = |tables: Vec<Value>| {
        let mut house = serde_json::to_value(ep.house.as_ref().unwrap()).unwrap();
        house["tables"] = json!(tables);
        json!({ "house": house, "config": "A" }).to_string()
    };
    let flat_table = {
        let mut t = table.clone();
        t["size"] = json!([0.0, 0.3]);
        t
    };
    let observations = format!("{base}/v1/sessions/{id}/observations");
    let sessions_url = format!("{base}/v1/sessions");
    let cases: Vec<(&str, String, Option<String>, u16, &str)> = vec![
        ("POST", observations.clone(), Some(format!("{{\"t\": {next_t}, \"value\": [0.1, 0.2]}}")), 422, "wrong_kind"),
        ("POST", observations.clone(), Some(without_points), 422, "missing_points"),
        ("POST", sessions_url.clone(), Some("{\"name\": 5}".into()), 422, "invalid_request"),
        ("POST", sessions_url.clone(), Some("{\"model\": \"kalman\"}".into()), 422, "unknown_model"),
        ("POST", sessions_url.clone(), Some(house_of(vec![])), 422, "invalid_house"),
        ("POST", sessions_url.clone(), Some(house_of(vec![table.clone(), table.clone()])), 422, "invalid_house"),
        ("POST", sessions_url.clone(), Some(house_of(vec![flat_table])), 422, "invalid_house"),
        ("GET", format!("{base}/v1/sessions/{id}/objects?min_confidence=2"), None, 422, "invalid_query"),
        ("GET", format!("{base}/v1/sessions/{id}/objects?min_confidence=high"), None, 422, "invalid_query"),
        ("GET", format!("{base}/v1/sessions/{id}/fetch?class=plant&from=1"), None, 422, "invalid_query"),
        ("GET", format!("{base}/v1/sessions/{id}/fetch?class=plant&from=1,inf"), None, 422, "invalid_query"),
        ("GET", format!("{base}/v1/sessions/{id}/fetch"), None, 422, "missing_class"),
        ("GET", format!("{base}/v1/sessions/{id}/fetch?class=sofa"), None, 422, "unknown_class"),
        ("GET", format!("{base}/v1/nothing-here"), None, 404, "no_route"),
    ];
    let check_unchanged = |base: &str, what: &str| {
        assert_eq!(objects(&a, base, &id), before, "{what} changed the memory");
        assert_eq!(sessions(base), 1, "{what} changed the sessions");
    };
    for (method, url, body, status, code) in &cases {
        let (got, v) = call(&a, method, url, body.as_deref());
        assert_eq!((got, v["error"]["code"].as_str().unwrap_or("")), (*status, *code), "{method} {url}: {v}");
        assert!(v["error"]["message"].as_str().is_some_and(|m| !m.is_empty()), "{code}: a message");
        check_unchanged(&base, code);
    }
    // A body without `Content-Type: application/json`.
    let refused = a.post(&observations).send(format!("{{\"t\": {next_t}, \"empty\": true}}")).unwrap();
    assert_eq!(refused.status().as_u16(), 415);
    let v: Value = serde_json::from_str(&refused.into_body().read_to_string().unwrap()).unwrap();
    assert_eq!(v["error"]["code"], "content_type");
    check_unchanged(&base, "content_type");
    server.stop().unwrap();

    // After a restart: the same memory, one session, and the next good observation is step 20.
    let server = start(dir, None);
    check_unchanged(&server.url(), "a restart");
    assert_eq!(observe(&a, &server.url(), &id, &obs[20..21])[0].step, 20);
    server.stop().unwrap();
}

/// The two failures that are the server's, not the request's: a log that cannot take a batch
/// (another writer holds the database) answers 500 `internal`, and while that request holds the only
/// permit of model work, any other gets 503 `busy`. Neither changes the session, in memory or in the
/// log.
#[test]
fn a_log_that_refuses_answers_internal_and_a_full_queue_busy_and_neither_changes_anything() {
    let tmp = scratch("internal-busy");
    let dir = tmp.path();
    let a = agent();
    let Twenty { server, id, obs, before, .. } = twenty_steps_in(dir, &a);
    server.stop().unwrap();
    let server = RunningServer::start(ServerConfig { queue: 1, ..config(dir, None) }).unwrap();
    let base = server.url();

    // Another writer takes the database's write lock: the server's append waits out SQLite's busy
    // timeout, then fails.
    let db = rusqlite::Connection::open(dir.join("data/obm.sqlite3")).unwrap();
    db.execute_batch("BEGIN IMMEDIATE").unwrap();
    let blocked = {
        let (url, body) = (format!("{base}/v1/sessions/{id}/observations"), serde_json::to_string(&obs[20]).unwrap());
        std::thread::spawn(move || call(&agent(), "POST", &url, Some(&body)))
    };
    // It has stepped (the step phase is timed before the append) and waits on the lock, holding the
    // one permit. Waited for on `/metrics`, which needs no permit: a request that needs one would
    // race the blocked one for it.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(3);
    loop {
        let response = a.get(&format!("{base}/metrics")).call().unwrap();
        let text = response.into_body().read_to_string().unwrap();
        if text.contains("obm_phase_duration_seconds_count{phase=\"step\"} 1") {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "the blocked request never stepped:\n{text}");
    }
    // Now any request that needs model work is refused at once.
    let (status, busy) = call(&a, "GET", &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"), None);
    assert_eq!(status, 503, "{busy}");
    assert_eq!(busy["error"]["code"], "busy", "{busy}");
    let (status, refused) = blocked.join().unwrap();
    assert_eq!((status, refused["error"]["code"].as_str()), (500, Some("internal")), "{refused}");
    db.execute_batch("ROLLBACK").unwrap();
    drop(db);

    let (status, v) = call(&a, "GET", &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"), None);
    assert_eq!((status, &v["steps"]), (200, &json!(20)), "{v}");
    assert_eq!(v["objects"], before, "the refused batch left the memory as it was");
    server.stop().unwrap();
    // Nor did it reach the log: after a restart the next observation is still step 20.
    let server = start(dir, None);
    assert_eq!(objects(&a, &server.url(), &id), before);
    assert_eq!(observe(&a, &server.url(), &id, &obs[20..21])[0].step, 20);
    server.stop().unwrap();
}

/// A stored session whose log no longer parses does not keep the others down: they come back as
/// they were, it is reported by `/healthz` and answered `unrestored` (its log kept) until deleted.
#[test]
fn a_corrupt_stored_session_is_reported_and_the_others_come_back() {
    let tmp = scratch("corrupt");
    let dir = tmp.path();
    let a = agent();
    let Twenty { server, ep, id, obs, before } = twenty_steps_in(dir, &a);
    let broken = create(&a, &server.url(), &ep);
    observe(&a, &server.url(), &broken, &obs[..5]);
    server.stop().unwrap();
    let db = rusqlite::Connection::open(dir.join("data/obm.sqlite3")).unwrap();
    let changed =
        db.execute("UPDATE observations SET obs = '{\"t\": ' WHERE session = ?1 AND seq = 3", [&broken]).unwrap();
    assert_eq!(changed, 1);
    drop(db);

    let server = start(dir, None);
    let base = server.url();
    assert_eq!(objects(&a, &base, &id), before, "the intact session is as it was");
    let (_, health) = call(&a, "GET", &format!("{base}/healthz"), None);
    assert_eq!(health["status"], "degraded", "{health}");
    assert_eq!(health["sessions"], 1, "{health}");
    assert_eq!(health["unrestored"][0]["id"], broken.as_str(), "{health}");
    assert!(health["unrestored"][0]["error"].as_str().unwrap().contains("does not parse"), "{health}");
    for (method, url, body) in [
        ("GET", format!("{base}/v1/sessions/{broken}/objects"), None),
        ("POST", format!("{base}/v1/sessions/{broken}/observations"), Some(serde_json::to_string(&obs[5]).unwrap())),
    ] {
        let (status, v) = call(&a, method, &url, body.as_deref());
        assert_eq!((status, v["error"]["code"].as_str()), (500, Some("unrestored")), "{method} {url}: {v}");
    }
    // The intact one goes on; deleting the broken one drops its log, and the server is healthy again.
    assert_eq!(observe(&a, &base, &id, &obs[20..21])[0].step, 20);
    assert_eq!(call(&a, "DELETE", &format!("{base}/v1/sessions/{broken}"), None).0, 204);
    assert_eq!(call(&a, "GET", &format!("{base}/healthz"), None).1, json!({ "status": "ok", "sessions": 1 }));
    assert_eq!(call(&a, "GET", &format!("{base}/v1/sessions/{broken}/objects"), None).0, 404);
    server.stop().unwrap();
    let server = start(dir, None);
    assert_eq!(call(&a, "GET", &format!("{server_url}/healthz", server_url = server.url()), None).1["status"], "ok");
    server.stop().unwrap();
}

#[test]
fn a_token_is_enforced_when_set() {
    let tmp = scratch("token");
    let dir = tmp.path();
    let server = start(dir, Some("s3cret"));
    let base = server.url();
    let a = agent();
    assert_eq!(call(&a, "POST", &format!("{base}/v1/sessions"), Some("{}")).0, 401);
    let wrong = a
        .post(&format!("{base}/v1/sessions"))
        .header("Authorization", "Bearer nope")
        .content_type("application/json")
        .send("{}")
        .unwrap();
    assert_eq!(wrong.status().as_u16(), 401);
    let right = a
        .post(&format!("{base}/v1/sessions"))
        .header("Authorization", "Bearer s3cret")
        .content_type("application/json")
        .send("{}")
        .unwrap();
    assert_eq!(right.status().as_u16(), 201);
    assert_eq!(call(&a, "GET", &format!("{base}/healthz"), None).0, 200, "health stays open");
    server.stop().unwrap();
}

#[test]
fn a_restarted_server_has_every_observation_and_the_same_memory_to_the_bit() {
    let tmp = scratch("restart");
    let dir = tmp.path();
    let ep = episode(2);
    let obs: Vec<Observation> = ep.steps.iter().map(|s| s.obs.clone()).collect();
    let a = agent();

    // Uninterrupted.
    let server = start(&dir.join("straight"), None);
    let id = create(&a, &server.url(), &ep);
    observe(&a, &server.url(), &id, &obs);
    let expected = objects(&a, &server.url(), &id);
    server.stop().unwrap();

    // Interrupted after 30 observations, then the rest after the restart.
    let server = start(&dir.join("restarted"), None);
    let id = create(&a, &server.url(), &ep);
    observe(&a, &server.url(), &id, &obs[..30]);
    server.stop().unwrap();
    let server = start(&dir.join("restarted"), None);
    observe(&a, &server.url(), &id, &obs[30..]);
    assert_eq!(objects(&a, &server.url(), &id), expected);
    server.stop().unwrap();
}

#[test]
fn a_session_past_several_snapshots_restarts_from_the_last_one_and_goes_on_to_the_bit() {
    let tmp = scratch("snapshots");
    let dir = tmp.path();
    let ep = episode(2);
    let obs: Vec<Observation> = ep.steps.iter().map(|s| s.obs.clone()).collect();
    assert!(obs.len() >= 40);
    let a = agent();
    let every_seven =
        |dir: &std::path::Path| RunningServer::start(ServerConfig { snapshot_every: 7, ..config(dir, None) });
    let fetch = |base: &str, id: &str| call(&a, "GET", &format!("{base}/v1/sessions/{id}/fetch?class=plant"), None);

    // Uninterrupted, in batches of five: snapshots are stored on the way and change nothing.
    let server = every_seven(&dir.join("straight")).unwrap();
    let id = create(&a, &server.url(), &ep);
    let mut straight = Vec::new();
    for batch in obs.chunks(5) {
        straight.extend(observe(&a, &server.url(), &id, batch));
    }
    let (expected, expected_plan) = (objects(&a, &server.url(), &id), fetch(&server.url(), &id));
    server.stop().unwrap();

    // 33 observations: snapshots after 10, 15, 25 and 30 (each batch that passes a multiple of 7).
    let server = every_seven(&dir.join("restarted")).unwrap();
    let id = create(&a, &server.url(), &ep);
    for batch in obs[..33].chunks(5) {
        observe(&a, &server.url(), &id, batch);
    }
    server.stop().unwrap();
    let recordings = dir.join("restarted/recordings");
    assert!(recordings.join(format!("{id}.rrd")).exists());
    let server = every_seven(&dir.join("restarted")).unwrap();
    // The restore started from the snapshot after 30 observations (its recording restarts there) and
    // replayed the three logged after it.
    assert!(recordings.join(format!("{id}.until-30.rrd")).exists(), "the last snapshot was the one restored");
    let mut resumed = Vec::new();
    for batch in obs[33..].chunks(5) {
        resumed.extend(observe(&a, &server.url(), &id, batch));
    }
    assert_eq!(resumed.len(), straight.len() - 33);
    assert_eq!(resumed, straight[33..], "every step after the restart is the uninterrupted run's");
    assert_eq!(objects(&a, &server.url(), &id), expected);
    assert_eq!(fetch(&server.url(), &id), expected_plan);
    server.stop().unwrap();
}

#[test]
fn concurrent_sessions_give_what_sequential_ones_give() {
    let tmp = scratch("concurrent");
    let dir = tmp.path();
    let server = start(dir, None);
    let base = server.url();
    let episodes: Vec<Episode> = (0..4).map(episode).collect();
    let a = agent();
    let sequential: Vec<Value> = episodes
        .iter()
        .map(|ep| {
            let id = create(&a, &base, ep);
            for s in &ep.steps {
                observe(&a, &base, &id, std::slice::from_ref(&s.obs));
            }
            objects(&a, &base, &id)
        })
        .collect();
    let concurrent: Vec<Value> = std::thread::scope(|scope| {
        let handles: Vec<_> = episodes
            .iter()
            .map(|ep| {
                let base = base.clone();
                scope.spawn(move || {
                    let a = agent();
                    let id = create(&a, &base, ep);
                    for s in &ep.steps {
                        observe(&a, &base, &id, std::slice::from_ref(&s.obs));
                    }
                    objects(&a, &base, &id)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(concurrent, sequential);
    server.stop().unwrap();
}

#[test]
fn the_learned_baselines_are_served_and_restored_by_replaying_their_log() {
    let tmp = scratch("baselines");
    let dir = tmp.path();
    let ep = episode(4);
    let obs: Vec<Observation> = ep.steps.iter().map(|s| s.obs.clone()).collect();
    let a = agent();
    for model in ["lstm", "set-transformer"] {
        let body = json!({ "house": ep.house, "config": "A", "model": model }).to_string();
        let server = start(&dir.join(model), None);
        let (status, v) = call(&a, "POST", &format!("{}/v1/sessions", server.url()), Some(&body));
        assert_eq!(status, 201, "{v}");
        assert_eq!(v["model"], model);
        let id = v["id"].as_str().unwrap().to_string();
        let steps = observe(&a, &server.url(), &id, &obs[..20]);
        assert_eq!(steps.len(), 20);
        assert!(steps.iter().all(|s| s.attention.is_empty()), "{model} has no slot attention to report");
        server.stop().unwrap();
        // No snapshot: the restart replays the whole log through the same weights.
        let server = start(&dir.join(model), None);
        observe(&a, &server.url(), &id, &obs[20..]);
        let restarted = objects(&a, &server.url(), &id);
        let fresh = create_with(&a, &server.url(), &body);
        observe(&a, &server.url(), &fresh, &obs);
        assert_eq!(restarted, objects(&a, &server.url(), &fresh), "{model}: restart changed the memory");
        server.stop().unwrap();
    }
    let server = start(&dir.join("unknown"), None);
    let body = json!({ "model": "kalman" }).to_string();
    let (status, v) = call(&a, "POST", &format!("{}/v1/sessions", server.url()), Some(&body));
    assert_eq!(status, 422);
    assert_eq!(v["error"]["code"], "unknown_model", "{v}");
    server.stop().unwrap();
}

fn create_with(agent: &ureq::Agent, base: &str, body: &str) -> String {
    let (status, v) = call(agent, "POST", &format!("{base}/v1/sessions"), Some(body));
    assert_eq!(status, 201, "{v}");
    v["id"].as_str().unwrap().to_string()
}
