//! Prints how long each meshing stage takes on one surface: `stage_times SURFACE [NODES]`.
use std::sync::Mutex;
use std::time::Instant;

use fissure_preprocess::stuffing::{Progress, Resolution, mesh_with};

/// Prints each stage's time when the next one starts.
struct Timer {
    current: Mutex<(String, Instant)>,
}

impl Progress for Timer {
    fn update(&self, stage: &str, _: f64) {
        if let Ok(mut c) = self.current.lock()
            && c.0 != stage
        {
            if !c.0.is_empty() {
                println!("  {:40} {:7.3} s", c.0, c.1.elapsed().as_secs_f64());
            }
            *c = (stage.to_string(), Instant::now());
        }
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let Some(path) = args.next() else {
        println!("usage: stage_times SURFACE [NODES]");
        return;
    };
    let nodes = args.next().and_then(|n| n.parse().ok()).unwrap_or(10_000);
    let t = Instant::now();
    let s = match fissure_preprocess::import::read_surface(std::path::Path::new(&path)) {
        Ok(s) => s,
        Err(e) => {
            println!("{e}");
            return;
        }
    };
    println!("read {:.3} s", t.elapsed().as_secs_f64());
    let timer = Timer { current: Mutex::new((String::new(), Instant::now())) };
    let t = Instant::now();
    match mesh_with(&s, Resolution::TargetNodes(nodes), &timer) {
        Ok((_, r)) => {
            timer.update("", 1.0);
            println!("total {:.3} s\n{r}", t.elapsed().as_secs_f64());
        }
        Err(e) => println!("{e}"),
    }
}
