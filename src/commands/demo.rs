//! `obm demo`: the whole product in one command. Starts the server in-process on a free loopback port
//! with the shipped weights, creates a session for a simulated test household, streams one episode's
//! observations over HTTP, asks a fetch plan for each class, and prints the memory beside the truth.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use obm_models::metrics::{WRONG_TABLE_PENALTY, score};
use obm_server::routes::HypothesisView;
use obm_server::{RunningServer, ServerConfig};
use obm_world::episode::{Split, TruthEntry};
use obm_world::sim::{Configuration, HouseholdConfig, household};
use serde_json::{Value, json};

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Household class configuration.
    #[arg(long, default_value = "A")]
    pub config: Configuration,
    /// Which simulated test episode to stream.
    #[arg(long, default_value_t = 0)]
    pub episode: u64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The session's recording, finalised when the demo ends.
    #[arg(long, default_value = "recordings/demo.rrd")]
    pub out: PathBuf,
}

fn post(agent: &ureq::Agent, url: &str, body: &Value) -> Result<Value> {
    let r = agent.post(url).send_json(body).with_context(|| format!("POST {url}"))?;
    let mut r = super::accepted(r).with_context(|| format!("POST {url}"))?;
    r.body_mut().read_json::<Value>().context("the answer is not JSON")
}

fn get(agent: &ureq::Agent, url: &str) -> Result<Value> {
    let r = agent.get(url).call().with_context(|| format!("GET {url}"))?;
    let mut r = super::accepted(r).with_context(|| format!("GET {url}"))?;
    r.body_mut().read_json::<Value>().context("the answer is not JSON")
}

pub fn run(args: &DemoArgs) -> Result<()> {
    let sim = household::generate(&HouseholdConfig::new(args.config), Split::Test, args.seed, args.episode);
    let episode = &sim.episode;
    let house = episode.house.clone().context("household episodes have a house")?;

    // A fresh database and recordings directory per run, removed however the run ends: the demo never
    // touches a real server's data.
    let tmp = tempfile::Builder::new().prefix("obm-demo-").tempdir().context("cannot create a scratch directory")?;
    let scratch = tmp.path();
    let mut config = ServerConfig::new("127.0.0.1:0".parse()?, scratch.join("data"));
    config.recordings = Some(scratch.join("recordings"));
    let server = RunningServer::start(config)?;
    let base = server.url();
    println!("server listening on {base} (in-process, shipped weights of configuration {})", args.config);

    // Statuses are checked by `accepted`, so that a refusal shows the server's message.
    let agent: ureq::Agent = ureq::Agent::config_builder().http_status_as_error(false).build().into();
    let created = post(
        &agent,
        &format!("{base}/v1/sessions"),
        &json!({ "house": house, "config": args.config.to_string(), "name": "demo" }),
    )?;
    let id = created["id"].as_str().context("the session has an id")?.to_string();
    println!("session {id}: {} tables", created["tables"]);

    let started = Instant::now();
    let mut latencies = Vec::with_capacity(episode.steps.len());
    for step in &episode.steps {
        let t0 = Instant::now();
        post(&agent, &format!("{base}/v1/sessions/{id}/observations"), &serde_json::to_value(&step.obs)?)?;
        latencies.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    latencies.sort_by(f64::total_cmp);
    let detections = episode.steps.iter().filter(|s| !s.obs.is_empty()).count();
    println!(
        "streamed {} observations ({detections} detections, {} empty looks) in {:.2} s: median {:.1} ms, max {:.1} ms per request",
        episode.steps.len(),
        episode.steps.len() - detections,
        started.elapsed().as_secs_f64(),
        latencies[latencies.len() / 2],
        latencies.last().copied().unwrap_or(0.0)
    );

    // The memory beside the truth, matched the way the paper's metrics match.
    let objects = get(&agent, &format!("{base}/v1/sessions/{id}/objects?min_confidence=0"))?;
    let views: Vec<HypothesisView> = serde_json::from_value(objects["objects"].clone())?;
    let truth = &episode.steps.last().context("the episode has steps")?.truth;
    let hypotheses: Vec<obm_models::Hypothesis> = views
        .iter()
        .map(|v| {
            let mut table_probs = vec![0.0; house.tables.len().max(v.table as usize + 1)];
            table_probs[v.table as usize] = v.table_probability;
            obm_models::Hypothesis {
                slot: v.slot,
                confidence: v.confidence,
                table_probs,
                offset: v.offset,
                class_probs: vec![],
            }
        })
        .collect();
    println!("\nwhat the memory believes after {} observations, beside the truth:", episode.steps.len());
    println!("| object | class | true table | true offset | slot | confidence | table | offset | error |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let scores = score(&hypotheses, truth);
    for (entry, s) in truth.iter().zip(&scores) {
        let TruthEntry::Object { object, class, table, offset, .. } = entry else { continue };
        let v = views.iter().find(|v| v.slot == s.slot).context("matched slot")?;
        let error = if s.correct_table { format!("{:.3} m", s.position_error) } else { "wrong table".into() };
        println!(
            "| {object} | {class} | {table} | ({:+.3}, {:+.3}) | {} | {:.2} | {} | ({:+.3}, {:+.3}) | {error} |",
            offset[0], offset[1], v.slot, v.confidence, v.table, v.offset[0], v.offset[1]
        );
    }
    let right = scores.iter().filter(|s| s.correct_table).count();
    let mean: f64 = scores.iter().map(|s| s.position_error).sum::<f64>() / scores.len().max(1) as f64;
    println!(
        "{right} of {} objects on the right table; mean position error {mean:.3} m (a wrong table counts {WRONG_TABLE_PENALTY})",
        scores.len()
    );

    println!("\nfetch plans (GET /v1/sessions/{id}/fetch?class=...):");
    for class in args.config.classes().map(|c| c.class) {
        let plan = get(&agent, &format!("{base}/v1/sessions/{id}/fetch?class={}", class.name()))?;
        let visits = plan["visits"].as_array().cloned().unwrap_or_default();
        let places: Vec<String> = visits
            .iter()
            .map(|v| {
                format!("table {} (slot {}, p={:.2})", v["table"], v["slot"], v["confidence"].as_f64().unwrap_or(0.0))
            })
            .collect();
        let first_holds = visits.first().is_some_and(|v| {
            truth.iter().any(|e| {
                matches!(e, TruthEntry::Object { class: c, table, .. } if *c == class && v["table"].as_u64() == Some(u64::from(*table)))
            })
        });
        let search: Vec<String> =
            plan["search"].as_array().into_iter().flatten().map(|l| l["table"].to_string()).collect();
        println!(
            "- {class}: {} ({:.1} m){}{}",
            if places.is_empty() { "nowhere to look yet".to_string() } else { places.join(" -> ") },
            plan["length"].as_f64().unwrap_or(0.0),
            if search.is_empty() { String::new() } else { format!(", then search tables {}", search.join(", ")) },
            if first_holds { "; the first place holds one" } else { "" }
        );
    }

    let session_rrd = scratch.join("recordings").join(format!("{id}.rrd"));
    server.stop()?; // finalises the recording
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::copy(&session_rrd, &args.out).with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "\nwrote {} (every step of the memory); open it with `pip install rerun-sdk==0.36.3 && rerun {}`",
        args.out.display(),
        args.out.display()
    );
    Ok(())
}
