//! `obm load`: a bounded load generator for a running `obm serve` (loopback only): N sessions stream M
//! simulated observations each, one request per observation (or per batch), and the run prints the
//! throughput and latency percentiles.
//!
//! Two ways to load a server:
//! - *closed loop* (the default): each session sends its next request as soon as the previous one is
//!   answered. This finds the largest throughput, and the latencies it reports are those of a server
//!   at saturation (with 32 sessions in flight, mean latency = 32 / throughput by Little's law).
//! - *open loop* (`--rate R`): requests are due on a fixed schedule, R observations/s over all
//!   sessions. A request's latency counts from when it was due, not from when it was sent, so a server
//!   that falls behind sees its delays counted rather than hidden (the "coordinated omission"
//!   correction of wrk2 and HdrHistogram). This is latency *at* a given throughput.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use obm_world::Observation;
use obm_world::episode::Split;
use obm_world::sim::{Configuration, HouseholdConfig, household};
use serde_json::{Value, json};

use super::accepted;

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
    /// Open loop: observations per second over all sessions, on a fixed schedule (default: closed
    /// loop, as fast as the server answers).
    #[arg(long)]
    pub rate: Option<f64>,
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
    if let Some(rate) = args.rate
        && !(rate.is_finite() && rate > 0.0)
    {
        bail!("--rate must be a positive number of observations per second (got {rate})");
    }
    // Open loop: session s's request i is due at start + (i + s / sessions) * interval.
    let interval = args.rate.map(|r| Duration::from_secs_f64(args.batch as f64 * args.sessions as f64 / r));
    let base = args.addr.trim_end_matches('/').to_string();
    eprintln!("preparing {} sessions x {} observations ...", args.sessions, args.observations);
    let streams: Vec<(Value, Vec<Observation>)> =
        (0..args.sessions).map(|s| stream(args.seed, s, args.observations)).collect();
    let auth = args.token.as_ref().map(|t| format!("Bearer {t}"));

    let ready = std::sync::Barrier::new(args.sessions);
    let start = std::sync::OnceLock::<Instant>::new();
    let results: Vec<Result<(Vec<f64>, Instant)>> = std::thread::scope(|scope| {
        let handles: Vec<_> = streams
            .iter()
            .enumerate()
            .map(|(session, (house, obs))| {
                let (base, auth, ready, start) = (&base, &auth, &ready, &start);
                scope.spawn(move || -> Result<(Vec<f64>, Instant)> {
                    // Statuses are checked by `accepted`, so that a refusal shows the server's message.
                    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
                    let with_auth = |r: ureq::RequestBuilder<ureq::typestate::WithBody>| match auth {
                        Some(a) => r.header("Authorization", a),
                        None => r,
                    };
                    let create = || -> Result<String> {
                        let response = with_auth(agent.post(format!("{base}/v1/sessions")))
                            .send_json(json!({ "house": house }))?;
                        let created: Value = accepted(response)?.body_mut().read_json()?;
                        Ok(created["id"].as_str().context("no session id")?.to_string())
                    };
                    let id = create().context("cannot create a session");
                    // The load starts once every session exists (creating them is not the load); a
                    // thread whose session failed still meets the others here, then gives up.
                    ready.wait();
                    let id = id?;
                    let url = format!("{base}/v1/sessions/{id}/observations");
                    let mut latencies = Vec::with_capacity(obs.len() / args.batch + 1);
                    let first_due = *start.get_or_init(|| Instant::now() + Duration::from_millis(10));
                    let mut last_done = first_due;
                    for (i, chunk) in obs.chunks(args.batch).enumerate() {
                        let body = if chunk.len() == 1 {
                            serde_json::to_string(&chunk[0])?
                        } else {
                            serde_json::to_string(chunk)?
                        };
                        let t0 = match interval {
                            Some(every) => {
                                let due = first_due + every.mul_f64(i as f64 + session as f64 / args.sessions as f64);
                                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                                    std::thread::sleep(wait);
                                }
                                due
                            }
                            None => Instant::now(),
                        };
                        let r = with_auth(agent.post(&url))
                            .content_type("application/json")
                            .send(&body)
                            .with_context(|| format!("session {id}"))?;
                        let mut r = accepted(r).with_context(|| format!("session {id}"))?;
                        r.body_mut().read_to_vec()?;
                        last_done = Instant::now();
                        latencies.push((last_done - t0).as_secs_f64() * 1e3);
                    }
                    Ok((latencies, last_done))
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("a load thread panicked")).collect()
    });
    let mut latencies: Vec<f64> = Vec::new();
    let mut end = None;
    for r in results {
        let (l, done) = r?;
        latencies.extend(l);
        end = end.max(Some(done));
    }
    let elapsed = match (start.get(), end) {
        (Some(&s), Some(e)) => e.saturating_duration_since(s).as_secs_f64(),
        _ => 0.0,
    };
    latencies.sort_by(f64::total_cmp);
    let total = args.sessions * args.observations;
    let mode = match args.rate {
        Some(r) => format!("open loop at {r:.0} observations/s"),
        None => "closed loop".to_string(),
    };
    println!(
        "{} sessions x {} observations ({} per request, {mode}): {total} observations in {elapsed:.2} s = {:.0} observations/s",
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
