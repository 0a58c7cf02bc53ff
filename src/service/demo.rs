//! `flexid demo`: the service with one simulated `traverse` axis streaming into it in real
//! time, and a line per second of what the identifiers say next to the truth.

use super::simulate::spawn_simulation;
use super::wire::{CreateAxis, EstimateWire, ParametersDoc, Params, SimulateRequest};
use super::{ServeConfig, serve, shutdown_signal};
use std::time::Duration;

/// The demo axis's id.
pub const AXIS: &str = "demo";

/// Runs the demo until Ctrl-C (or for `duration` when given).
pub async fn run(
    cfg: ServeConfig,
    duration: Option<Duration>,
    speed: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let opened = cfg.clone();
    let state = tokio::task::spawn_blocking(move || opened.open_state()).await??;
    let listener = tokio::net::TcpListener::bind(cfg.bind).await?;
    let addr = listener.local_addr()?;
    if state.axis(AXIS).is_none() {
        let req = CreateAxis {
            id: AXIS.into(),
            sample_period_s: 1e-4,
            initial: None,
            identifiers: None,
            sensors: None,
            drive: None,
            columns: None,
        };
        super::axis::create(&state, &req)?;
    }
    let axis = state.axis(AXIS).ok_or("demo axis missing")?;
    spawn_simulation(
        state.clone(),
        axis.clone(),
        &SimulateRequest {
            scenario: "traverse".into(),
            speed,
            duration_s: None,
            looped: true,
            seed: None,
        },
    )
    .map_err(|e| e.detail)?;
    println!(
        "flexid demo: live page on http://{addr}/ (the JSON: http://{addr}/v1/axes/{AXIS}/parameters)"
    );
    println!(
        "simulated axis 'traverse' streaming into axis '{AXIS}' at {speed}x real time; Ctrl-C stops"
    );
    println!(
        "{:>6}  {:>28} {:<23}  {:>28} {:<23}  {:>28}  {:>7}",
        "t [s]",
        "EKF fn [Hz] xi M1 [kg] mu",
        "status",
        "RLS fn [Hz] xi M1 [kg] mu",
        "status",
        "truth fn [Hz] xi M1 [kg] mu",
        "obs.ver"
    );
    let printer = {
        let axis = axis.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            tick.tick().await;
            loop {
                tick.tick().await;
                if let Ok(doc) = axis.parameters() {
                    println!("{}", line(&doc));
                }
            }
        })
    };
    let shutdown = async move {
        match duration {
            Some(d) => tokio::select! {
                _ = tokio::time::sleep(d) => {},
                _ = shutdown_signal() => {},
            },
            None => shutdown_signal().await,
        }
    };
    serve(listener, state.clone(), shutdown).await?;
    printer.abort();
    if let Ok(mut sim) = axis.simulation.lock()
        && let Some(task) = sim.take()
    {
        task.abort();
    }
    Ok(())
}

fn triple(p: Option<&Params>) -> String {
    match p {
        None => format!("{:>28}", "-"),
        Some(p) => format!(
            "{:>7.2} {:>6.4} {:>6.2} {:>6.4}",
            p.fn_hz, p.xi, p.m1_kg, p.mu
        ),
    }
}

fn line(doc: &ParametersDoc) -> String {
    // The full status word, as the API and the live page say it (never cut).
    let status = |e: &Option<EstimateWire>| e.as_ref().map_or("-", |e| e.status);
    format!(
        "{:>6.1}  {} {:<23}  {} {:<23}  {}  {:>7}",
        doc.truth.map_or(f64::NAN, |t| t.t),
        triple(doc.ekf.as_ref().map(|e| &e.params)),
        status(&doc.ekf),
        triple(doc.rls.as_ref().map(|e| &e.params)),
        status(&doc.rls),
        triple(doc.truth.as_ref().map(|t| &t.params)),
        doc.observer.version
    )
}
