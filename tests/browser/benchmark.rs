//! Frame sets per second through the page's worker.

use std::time::{Duration, Instant};

use anyhow::ensure;
use bodycap_tests::chrome::{self};
use fantoccini::Locator;

use crate::{
    WORKFLOW_PATIENCE, built_app, long_tasks, no_console_errors, standalone_page, watch_long_tasks,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs the built wasm app and Chromium; run by `cargo xtask test`"]
pub(super) async fn benchmark_triplets_per_second_in_chromium() -> anyhow::Result<()> {
    let web_dir = built_app()?;
    let (_site, _driver, client) = standalone_page(&web_dir).await?;
    let outcome = async {
        // The page's own frames while the worker computes: the gaps between
        // animation frames are what a user feels.
        client
            .execute(
                "window.__frameTimes = []; \
                 const tick = (t) => { window.__frameTimes.push(t); requestAnimationFrame(tick); }; \
                 requestAnimationFrame(tick);",
                vec![],
            )
            .await?;
        watch_long_tasks(&client, "__longTasks").await?;
        // The observer sees a task the page is known to block for: a busy
        // wait of 70 ms, then its record is cleared for the benchmark.
        client
            .execute(
                "setTimeout(() => { const t0 = performance.now(); \
                   while (performance.now() - t0 < 70) {} }, 0);",
                vec![],
            )
            .await?;
        tokio::time::sleep(Duration::from_millis(500)).await;
        let (probe, _) = long_tasks(&client, "__longTasks").await?;
        ensure!(probe >= 1, "the Long Tasks observer missed a 70 ms task");
        client
            .execute("window.__longTasks.length = 0;", vec![])
            .await?;
        client.find(Locator::Id("run-bench")).await?.click().await?;
        let started = Instant::now();
        let rate = loop {
            if let Some(rate) = chrome::attribute(&client, "workflow", "data-triplets-per-s").await?
            {
                break rate.parse::<f64>()?;
            }
            ensure!(started.elapsed() < WORKFLOW_PATIENCE, "no benchmark figure");
            tokio::time::sleep(Duration::from_millis(250)).await;
        };
        let gaps = client
            .execute(
                "const t = window.__frameTimes; const gaps = []; \
                 for (let i = 1; i < t.length; i++) gaps.push(t[i] - t[i - 1]); \
                 gaps.sort((a, b) => a - b); \
                 const mean = gaps.reduce((a, b) => a + b, 0) / Math.max(gaps.length, 1); \
                 return [gaps[gaps.length - 1] || 0, t.length, mean, gaps[Math.floor(0.95 * (gaps.length - 1))] || 0, \
                         gaps.filter((g) => g > 50).length];",
                vec![],
            )
            .await?;
        let worst_gap_ms = gaps[0].as_f64().unwrap_or(f64::NAN);
        let frames = gaps[1].as_u64().unwrap_or(0);
        let (mean_gap_ms, p95_gap_ms) = (
            gaps[2].as_f64().unwrap_or(f64::NAN),
            gaps[3].as_f64().unwrap_or(f64::NAN),
        );
        // Tasks of the page's main thread over 50 ms (the Long Tasks API):
        // what blocks the page itself, apart from the gaps the machine's
        // scheduling leaves between frames.
        let (long_count, longest_task_ms) = long_tasks(&client, "__longTasks").await?;
        let long_gaps = gaps[4].as_u64().unwrap_or(0);
        println!(
            "browser benchmark (wasm, SIMD, in a Web Worker): {rate:.1} triplets/s through \
             detect → correspond → intersect → track → fit at 3 × 768 × 576 (100 sets); \
             the page drew {frames} frames meanwhile, {mean_gap_ms:.1} ms apart on average, \
             95 % within {p95_gap_ms:.1} ms, {long_gaps} over 50 ms, longest {worst_gap_ms:.1} ms; \
             main-thread tasks \
             over 50 ms: {long_count} (longest {longest_task_ms:.1} ms) \
             (native: `cargo bench -p solver --bench pipeline -- workflow`)"
        );
        ensure!(rate > 0.0, "no throughput");
        no_console_errors(&client).await?;
        anyhow::Ok(())
    }
    .await;
    let _ = client.close().await;
    outcome
}
