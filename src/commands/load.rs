//! `obm load`: a bounded load generator for a running `obm serve` (loopback only): N sessions stream M
//! simulated observations each, one request per observation (or per batch), and the run prints the
//! throughput and latency percentiles.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use obm_world::Observation;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};
use serde_json::{Value, json};

#[derive(Args, Debug)]
pub struct LoadArgs {
    /// The server, e.g. http://127.0.0.1:8080 (loopback addresses only).
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub addr: String,
    #[arg(long, default_value_t = 32)]
    pub sessions: usize,
    /// Observations per session.
    #[arg(long, default_value_t = 500)]
    pub observations: usize,
    /// Observations per request.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    #[arg(long, env = "OBM_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Observations of simulated test households, one episode after another with a clock that keeps going.
fn stream(seed: u64, session: usize, n: usize) -> (Value, Vec<Observation>) {
    let config = HouseholdConfig::new(Configuration::A);
    let mut out = Vec::with_capacity(n);
    let mut house = Value::Null;
    let mut offset = 0;
    let mut index = session as u64 * 1000;
    while out.len() < n {
        let ep = household::generate(&config, Split::Test, seed, index).episode;
        if house.is_null() {
            house = serde_json::to_value(&ep.house).expect("a house serialises");
        }
        let last_t = ep.steps.last().map(|s| s.obs.t()).unwrap_or(0);
        for s in ep.steps.into_iter().take(n - out.len()) {
            // The same house throughout: later episodes' observations are re-timed onto one clock.
            let mut v = serde_json::to_value(&s.obs).expect("an observation serialises");
            v["t"] = json!(s.obs.t() + offset);
            out.push(serde_json::from_value(v).expect("re-timed observation"));
        }
        offset += last_t + 1;
        index += 1;
    }
    (house, out)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

pub fn run(args: &LoadArgs) -> Result<()> {
    let host = args.addr.trim_start_matches("http://").split(['/', ':']).next().unwrap_or("");
    if !["127.0.0.1", "localhost", "[::1]"].contains(&host) {
        bail!("obm load only targets loopback addresses (got {:?}): it is a benchmark, not a stress tool", args.addr);
    }
    if args.sessions == 0 || args.observations == 0 || args.batch == 0 || args.sessions * args.observations > 10_000_000
    {
        bail!("--sessions, --observations and --batch must be positive, and at most 10,000,000 observations in all");
    }
    let base = args.addr.trim_end_matches('/').to_string();
    eprintln!("preparing {} sessions x {} observations ...", args.sessions, args.observations);
    let streams: Vec<(Value, Vec<Observation>)> =
        (0..args.sessions).map(|s| stream(args.seed, s, args.observations)).collect();
    let auth = args.token.as_ref().map(|t| format!("Bearer {t}"));

    let started = Instant::now();
    let results: Vec<Result<Vec<f64>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = streams
            .iter()
            .map(|(house, obs)| {
                let (base, auth) = (&base, &auth);
                scope.spawn(move || -> Result<Vec<f64>> {
                    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(true).build().into();
                    let with_auth = |r: ureq::RequestBuilder<ureq::typestate::WithBody>| match auth {
                        Some(a) => r.header("Authorization", a),
                        None => r,
                    };
                    let created: Value = with_auth(agent.post(format!("{base}/v1/sessions")))
                        .send_json(json!({ "house": house }))
                        .context("cannot create a session")?
                        .body_mut()
                        .read_json()?;
                    let id = created["id"].as_str().context("no session id")?.to_string();
                    let url = format!("{base}/v1/sessions/{id}/observations");
                    let mut latencies = Vec::with_capacity(obs.len() / args.batch + 1);
                    for chunk in obs.chunks(args.batch) {
                        let body = if chunk.len() == 1 {
                            serde_json::to_string(&chunk[0])?
                        } else {
                            serde_json::to_string(chunk)?
                        };
                        let t0 = Instant::now();
                        let mut r = with_auth(agent.post(&url))
                            .content_type("application/json")
                            .send(&body)
                            .with_context(|| format!("session {id}"))?;
                        r.body_mut().read_to_vec()?;
                        latencies.push(t0.elapsed().as_secs_f64() * 1e3);
                    }
                    Ok(latencies)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("a load thread panicked")).collect()
    });
    let elapsed = started.elapsed().as_secs_f64();
    let mut latencies: Vec<f64> = Vec::new();
    for r in results {
        latencies.extend(r?);
    }
    latencies.sort_by(f64::total_cmp);
    let total = args.sessions * args.observations;
    println!(
        "{} sessions x {} observations ({} per request): {total} observations in {elapsed:.2} s = {:.0} observations/s",
        args.sessions,
        args.observations,
        args.batch,
        total as f64 / elapsed
    );
    println!(
        "request latency: p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} requests)",
        percentile(&latencies, 0.5),
        percentile(&latencies, 0.9),
        percentile(&latencies, 0.99),
        latencies.last().copied().unwrap_or(0.0),
        latencies.len()
    );
    Ok(())
}
