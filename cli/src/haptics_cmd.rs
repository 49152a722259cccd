//! `fissure haptics SCENE --device scripted|scripted:FILE|udp:PORT --out DIR`: physics and the
//! 1 kHz haptic loop together; writes the loop's force log next to the physics-rate forces and
//! prints the loop's period, the force's continuity and how well the local model predicts the
//! next physics step.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};

use fissure::haptics::udp::UdpDevice;
use fissure::haptics::{
    DeviceLimits, HapticRun, RenderSettings, ScriptedDevice, SessionSettings, run_simulated, run_wall_clock,
};
use fissure::pipeline::ScenePipeline;

/// `--clock`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Clock {
    /// The loop on its own thread at its rate in wall-clock time; physics as fast as it can.
    Wall,
    /// Deterministic simulated time (each step's samples use the step before's model).
    Simulated,
}

/// Scene, device and what to write.
#[derive(Args, Clone, Debug)]
pub struct HapticsArgs {
    /// A built-in scene, a scenario source (.toml) or a package (.fsp).
    pub scene: String,
    /// `scripted` (the instrument's own scripted motion), `scripted:FILE` (a trajectory CSV:
    /// t,x,y,z or t,x,y,z,qw,qx,qy,qz) or `udp:PORT` (the network bridge; port 0 picks one).
    #[arg(long, default_value = "scripted")]
    pub device: String,
    /// The instrument the device drives (default: the first).
    #[arg(long)]
    pub instrument: Option<String>,
    /// Physics steps to run.
    #[arg(long, default_value_t = 150)]
    pub steps: usize,
    /// Size scale of a built-in scene.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Where physics and the condensed stiffness run (the GPU's in f32).
    #[arg(long, value_enum, default_value_t = crate::args::Backend::Cpu)]
    pub backend: crate::args::Backend,
    /// Clock (a UDP device always runs on the wall clock).
    #[arg(long, value_enum, default_value_t = Clock::Wall)]
    pub clock: Clock,
    /// Haptic loop rate, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Hand-over from one physics step's model to the next, milliseconds.
    #[arg(long, default_value_t = 5.0)]
    pub handover_ms: f64,
    /// Turn the passivity controller off.
    #[arg(long)]
    pub no_passivity: bool,
    /// Render the held physics-rate force (the paper's way) instead of the local model.
    #[arg(long)]
    pub hold: bool,
    /// Let the loop's thread sleep between ticks instead of busy-waiting (frees a core; ticks
    /// come late on a loaded machine).
    #[arg(long)]
    pub sleep: bool,
    /// The device's largest force, newtons.
    #[arg(long, default_value_t = DeviceLimits::default().max_force_n)]
    pub max_force: f64,
    /// The device's stiffest stable spring, N/m.
    #[arg(long, default_value_t = DeviceLimits::default().max_stiffness_n_per_m)]
    pub max_stiffness: f64,
    /// Model the instrument's rotation too (a 6-DOF local model: six condensed-stiffness
    /// solves per step; the force and torque follow the device's orientation).
    #[arg(long)]
    pub rotation: bool,
    /// The device's largest torque, N m (0: it renders none; the torque is sent for
    /// information).
    #[arg(long, default_value_t = DeviceLimits::default().max_torque_n_m)]
    pub max_torque: f64,
    /// The device's stiffest stable rotational spring, N m / rad.
    #[arg(long, default_value_t = DeviceLimits::default().max_rotational_stiffness_n_m_per_rad)]
    pub max_rotational_stiffness: f64,
    /// Physics threads (default: all cores but the loop's).
    #[arg(long)]
    pub threads: Option<usize>,
    /// The GPU backend's options.
    #[command(flatten)]
    pub gpu: crate::args::GpuArgs,
    /// CG relative tolerance (default: the scene's).
    #[arg(long)]
    pub tol: Option<f64>,
    /// Start the condensed-stiffness solves from zero each step, not from the last step's
    /// solutions (to measure what the warm start saves).
    #[arg(long)]
    pub cold_stiffness: bool,
    /// Relative tolerance of the condensed-stiffness solves.
    #[arg(long, default_value_t = 1e-3)]
    pub stiffness_tol: f64,
    /// Seconds to wait for the device's first pose (a UDP client) before giving up.
    #[arg(long, default_value_t = 30.0)]
    pub wait: f64,
    /// Write the driven instrument's scripted path as a trajectory file (t,x,y,z,qw,qx,qy,qz
    /// at the loop rate, over the steps' time) and exit: a replay for a driver program.
    #[arg(long)]
    pub write_trajectory: Option<PathBuf>,
    /// Output folder: haptics.csv (the loop's samples), physics.csv (per step), summary.json,
    /// force.svg.
    #[arg(long, default_value = "out-haptics")]
    pub out: PathBuf,
}

pub fn run(args: HapticsArgs) -> Result<()> {
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()).saturating_sub(1).max(1));
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("physics thread pool")?;
    pool.install(|| run_in_pool(args, threads))
}

fn run_in_pool(args: HapticsArgs, threads: usize) -> Result<()> {
    let mut spec = crate::package_cmd::load_scene(&args.scene, args.scale)?;
    for (name, value) in [("--stiffness-tol", args.stiffness_tol), ("--wait", args.wait)]
        .into_iter()
        .chain(args.tol.map(|t| ("--tol", t)))
    {
        if !(value.is_finite() && value > 0.0) {
            bail!("{name}: expected a finite value > 0, got {value}");
        }
    }
    if let Some(tol) = args.tol {
        spec.settings.rel_tol = tol;
    }
    args.gpu.apply(&mut spec.settings);
    if spec.instruments.is_empty() {
        bail!("{}: the scene has no instrument for a haptic device to drive", args.scene);
    }
    let instrument = match &args.instrument {
        None => 0,
        Some(name) => spec.instruments.iter().position(|i| &i.name == name).with_context(|| {
            let names: Vec<_> = spec.instruments.iter().map(|i| i.name.as_str()).collect();
            format!("{}: no instrument {name:?} (it has {names:?})", args.scene)
        })?,
    };
    let motion = spec.instruments[instrument].motion.clone();
    let orientation = motion.pose(0.0).orientation;
    let limits = DeviceLimits {
        max_force_n: args.max_force,
        max_stiffness_n_per_m: args.max_stiffness,
        max_torque_n_m: args.max_torque,
        max_rotational_stiffness_n_m_per_rad: args.max_rotational_stiffness,
    };
    let render = RenderSettings {
        rate_hz: args.rate,
        handover_s: args.handover_ms * 1e-3,
        passivity: !args.no_passivity,
        local_model: !args.hold,
        spin: !args.sleep,
    };
    render
        .validate(&limits)
        .map_err(|e| anyhow::anyhow!("haptics settings (--rate, --handover-ms, --max-force, --max-stiffness): {e}"))?;
    let name = spec.instruments[instrument].name.clone();
    let (mut scene, fallback) = ScenePipeline::new(spec, args.backend.into())?;
    if let Some(msg) = fallback {
        eprintln!("{msg}");
    }
    let settings = SessionSettings {
        instrument,
        render,
        steps: args.steps,
        stiffness_rel_tol: Some(args.stiffness_tol),
        stiffness_warm_start: !args.cold_stiffness,
        wait_for_device_s: args.wait,
        rotation: args.rotation,
    };
    if let Some(path) = &args.write_trajectory {
        let duration = args.steps as f64 * scene.backend().settings().dt_s;
        let n = (duration * args.rate).round() as usize;
        let mut text = String::from("time_s,x_m,y_m,z_m,qw,qx,qy,qz\n");
        for k in 0..=n {
            let t = k as f64 / args.rate;
            let p = motion.pose(t);
            let (x, q) = (p.position_m, p.orientation);
            let _ = writeln!(text, "{t},{},{},{},{},{},{},{}", x[0], x[1], x[2], q[0], q[1], q[2], q[3]);
        }
        fissure::io::write_atomic(path, text.as_bytes())?;
        println!("wrote {} ({} poses over {duration} s)", path.display(), n + 1);
        return Ok(());
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating output folder {}", args.out.display()))?;
    println!(
        "haptics: {}, {} nodes, device drives {name:?}, loop {} Hz, physics dt {} ms on {} ({threads} physics threads), {} steps",
        scene.name,
        scene.backend().model().num_nodes(),
        args.rate,
        scene.backend().settings().dt_s * 1e3,
        scene.backend().describe(),
        args.steps
    );
    let traffic = scene.backend().transfers();
    let (run, clock) = if let Some(port) = args.device.strip_prefix("udp:") {
        let port: u16 =
            port.parse().with_context(|| format!("--device {}: expected udp:PORT (0-65535)", args.device))?;
        let dev = UdpDevice::bind(([127, 0, 0, 1], port).into(), limits)?;
        // The test harness and driver programs read the port from this line.
        println!("listening on {}", dev.local_addr()?);
        let (run, dev) = run_wall_clock(&mut scene, dev, &settings)?;
        println!("udp bridge: {:?}", dev.counts);
        (run, Clock::Wall)
    } else {
        let dev = match args.device.strip_prefix("scripted") {
            Some("") => ScriptedDevice::new(motion, limits),
            Some(file) if file.starts_with(':') => {
                ScriptedDevice::from_file(Path::new(&file[1..]), orientation, limits)?
            }
            _ => bail!("--device {}: expected scripted, scripted:FILE or udp:PORT", args.device),
        };
        match args.clock {
            Clock::Wall => (run_wall_clock(&mut scene, dev, &settings)?.0, Clock::Wall),
            Clock::Simulated => {
                let mut dev = dev;
                (run_simulated(&mut scene, &mut dev, &settings)?, Clock::Simulated)
            }
        }
    };
    let moved = scene.backend().transfers().since(traffic);
    if !moved.is_zero() {
        let per = |v: u64| v as f64 / run.physics.len().max(1) as f64;
        println!(
            "host and GPU per physics step (mean, with the condensed stiffness and the proxy): {:.1} host waits, {:.1} submissions, {:.0} bytes down, {:.0} bytes up",
            per(moved.host_waits),
            per(moved.submissions),
            per(moved.bytes_down),
            per(moved.bytes_up)
        );
    }
    let held = held_force(&run);
    let lp = lowpass_1hz(&run, &held);
    let summary = summarise(&run, clock, &lp);
    write_outputs(&args.out, &run, &summary, (&held, &lp))?;
    print_summary(&summary);
    Ok(())
}

/// Percentiles of a sample (sorted copy): p50, p90, p99, max.
fn percentiles(v: &[f64]) -> [f64; 4] {
    if v.is_empty() {
        return [f64::NAN; 4];
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let at = |q: f64| s[((q * (s.len() - 1) as f64).round() as usize).min(s.len() - 1)];
    [at(0.5), at(0.9), at(0.99), s[s.len() - 1]]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// The figures a run gives.
#[derive(serde::Serialize)]
pub struct Summary {
    clock: &'static str,
    samples: usize,
    steps: usize,
    stiffness_available: bool,
    /// Loop period, ms: p50, p90, p99, max (wall clock only).
    period_ms: [f64; 4],
    periods_over_1_2_ms: usize,
    /// Largest force change between two loop samples, N, and between two physics steps.
    max_sample_jump_n: f64,
    max_physics_jump_n: f64,
    /// Relative error of the local model's prediction of the next step's force (steps whose
    /// force is over 5% of the peak): p50, p90, p99, max; and of holding the force.
    prediction_error: [f64; 4],
    hold_error: [f64; 4],
    predicted_steps: usize,
    within_5_percent: f64,
    /// The local model's error over the pairs whose second step had no contact event or
    /// fracture, and over those that had one: p50, p90, p99, max, and how many.
    prediction_error_quiet: [f64; 4],
    quiet_steps: usize,
    prediction_error_events: [f64; 4],
    event_steps: usize,
    /// The paper's 1 Hz low-pass of the physics-rate force against the loop's force: the lag
    /// that fits best, ms, and the RMS difference at that lag and at none, relative to the
    /// loop force's RMS.
    lowpass_lag_ms: f64,
    lowpass_rms_error_at_lag: f64,
    lowpass_rms_error: f64,
    final_energy_j: f64,
    passivity_samples: usize,
    saturated_samples: usize,
    step_ms_median: f64,
    stiffness_ms_median: f64,
    stiffness_unconverged: usize,
    peak_force_n: f64,
}

/// The physics-rate force as a device would have felt it held between steps (each step's force
/// from when its model was ready), at the loop's sample times.
fn held_force(run: &HapticRun) -> Vec<[f64; 3]> {
    let mut k = 0;
    run.samples
        .iter()
        .map(|s| {
            while k + 1 < run.physics.len() && run.physics[k + 1].ready_s <= s.time_s {
                k += 1;
            }
            run.physics.get(k).filter(|p| p.ready_s <= s.time_s).map_or([0.0; 3], |p| p.model.force_n)
        })
        .collect()
}

/// The paper's filter: first order, 1 Hz cut-off, on the held physics-rate force
/// ([`held_force`]), at the loop's sample times.
fn lowpass_1hz(run: &HapticRun, held: &[[f64; 3]]) -> Vec<[f64; 3]> {
    let rc = 1.0 / (2.0 * std::f64::consts::PI);
    let mut y = [0.0; 3];
    let mut last_t = run.samples.first().map_or(0.0, |s| s.time_s);
    run.samples
        .iter()
        .zip(held)
        .map(|(s, &f)| {
            let h = (s.time_s - last_t).max(0.0);
            last_t = s.time_s;
            let a = h / (rc + h);
            for c in 0..3 {
                y[c] += a * (f[c] - y[c]);
            }
            y
        })
        .collect()
}

fn summarise(run: &HapticRun, clock: Clock, lp: &[[f64; 3]]) -> Summary {
    let periods: Vec<f64> = run.periods_s.iter().map(|p| p * 1e3).collect();
    let peak = run.physics.iter().map(|p| norm(p.model.force_n)).fold(0.0, f64::max);
    let (pred, hold) = run.prediction_errors(0.05, None);
    let (quiet, _) = run.prediction_errors(0.05, Some(false));
    let (eventful, _) = run.prediction_errors(0.05, Some(true));
    let max_jump = |v: &mut dyn Iterator<Item = [f64; 3]>| {
        let mut last: Option<[f64; 3]> = None;
        let mut m: f64 = 0.0;
        for f in v {
            if let Some(l) = last {
                m = m.max(norm(sub(f, l)));
            }
            last = Some(f);
        }
        m
    };
    let sample_dt = if run.samples.len() > 1 {
        (run.samples[run.samples.len() - 1].time_s - run.samples[0].time_s) / (run.samples.len() - 1) as f64
    } else {
        0.0
    };
    let rendered: Vec<[f64; 3]> = run.samples.iter().map(|s| s.force_n).collect();
    let rms = |shift: usize| {
        let (mut e, mut s, mut n) = (0.0, 0.0, 0);
        for i in 0..rendered.len().saturating_sub(shift) {
            e += norm(sub(lp[i + shift], rendered[i])).powi(2);
            s += norm(rendered[i]).powi(2);
            n += 1;
        }
        if n == 0 || s == 0.0 { f64::NAN } else { (e / s).sqrt() }
    };
    // Lags up to 2 s (the 1 Hz filter's lag is about 0.16 s).
    let max_shift = (rendered.len() / 2).min((2.0 / sample_dt.max(1e-6)) as usize);
    let (mut best, mut best_e) = (0, f64::INFINITY);
    for shift in (0..max_shift).step_by(5) {
        let e = rms(shift);
        if e < best_e {
            (best, best_e) = (shift, e);
        }
    }
    let steps_ms: Vec<f64> = run.physics.iter().map(|p| p.step_ms).collect();
    let stiff_ms: Vec<f64> = run.physics.iter().filter(|p| p.contact_nodes > 0).map(|p| p.stiffness_ms).collect();
    Summary {
        clock: if clock == Clock::Wall { "wall" } else { "simulated" },
        samples: run.samples.len(),
        steps: run.physics.len(),
        stiffness_available: run.stiffness_available,
        period_ms: percentiles(&periods),
        periods_over_1_2_ms: periods.iter().filter(|&&p| p > 1.2).count(),
        max_sample_jump_n: max_jump(&mut run.samples.iter().map(|s| s.force_n)),
        max_physics_jump_n: max_jump(&mut run.physics.iter().map(|p| p.model.force_n)),
        prediction_error: percentiles(&pred),
        hold_error: percentiles(&hold),
        predicted_steps: pred.len(),
        prediction_error_quiet: percentiles(&quiet),
        quiet_steps: quiet.len(),
        prediction_error_events: percentiles(&eventful),
        event_steps: eventful.len(),
        within_5_percent: pred.iter().filter(|&&e| e <= 0.05).count() as f64 / pred.len().max(1) as f64,
        lowpass_lag_ms: best as f64 * sample_dt * 1e3,
        lowpass_rms_error_at_lag: best_e,
        lowpass_rms_error: rms(0),
        final_energy_j: run.absorbed_energy_j().0,
        passivity_samples: run.samples.iter().filter(|s| norm(s.passivity_force_n) > 0.0).count(),
        saturated_samples: run.samples.iter().filter(|s| s.saturated).count(),
        step_ms_median: crate::stats::median(&steps_ms),
        stiffness_ms_median: crate::stats::median(&stiff_ms),
        stiffness_unconverged: run.physics.iter().filter(|p| !p.stiffness_converged).count(),
        peak_force_n: peak,
    }
}

fn print_summary(s: &Summary) {
    let [p50, p90, p99, max] = s.period_ms;
    if s.clock == "wall" {
        println!(
            "loop period: p50 {p50:.3} ms, p90 {p90:.3} ms, p99 {p99:.3} ms, max {max:.3} ms; {} of {} over 1.2 ms",
            s.periods_over_1_2_ms, s.samples
        );
    }
    println!(
        "force continuity: largest change between loop samples {:.3e} N, between physics steps {:.3e} N (peak force {:.3e} N)",
        s.max_sample_jump_n, s.max_physics_jump_n, s.peak_force_n
    );
    let [e50, e90, e99, emax] = s.prediction_error;
    let [h50, h90, _, hmax] = s.hold_error;
    println!(
        "next-step prediction over {} steps: local model p50 {:.2}%, p90 {:.2}%, p99 {:.2}%, max {:.2}% ({:.0}% within 5%); holding the force p50 {:.2}%, p90 {:.2}%, max {:.2}%",
        s.predicted_steps,
        100.0 * e50,
        100.0 * e90,
        100.0 * e99,
        100.0 * emax,
        100.0 * s.within_5_percent,
        100.0 * h50,
        100.0 * h90,
        100.0 * hmax
    );
    let [q50, q90, _, qmax] = s.prediction_error_quiet;
    let [v50, v90, _, vmax] = s.prediction_error_events;
    println!(
        "  of which {} steps without a contact event or fracture: p50 {:.2}%, p90 {:.2}%, max {:.2}%; {} with one: p50 {:.2}%, p90 {:.2}%, max {:.2}%",
        s.quiet_steps,
        100.0 * q50,
        100.0 * q90,
        100.0 * qmax,
        s.event_steps,
        100.0 * v50,
        100.0 * v90,
        100.0 * vmax
    );
    println!(
        "1 Hz low-pass (paper): best-fit lag {:.0} ms, RMS difference from the loop force {:.1}% at that lag, {:.1}% at none",
        s.lowpass_lag_ms,
        100.0 * s.lowpass_rms_error_at_lag,
        100.0 * s.lowpass_rms_error
    );
    println!(
        "energy absorbed {:.3e} J; passivity controller active in {} samples, force saturated in {}; step median {:.2} ms, condensed stiffness median {:.2} ms ({} unconverged){}",
        s.final_energy_j,
        s.passivity_samples,
        s.saturated_samples,
        s.step_ms_median,
        s.stiffness_ms_median,
        s.stiffness_unconverged,
        if s.stiffness_available { "" } else { "; no condensed stiffness on this backend (held force + proxy)" }
    );
}

/// `forces`: the held physics-rate force and its 1 Hz low-pass at the sample times (the plot).
fn write_outputs(dir: &Path, run: &HapticRun, summary: &Summary, forces: (&[[f64; 3]], &[[f64; 3]])) -> Result<()> {
    let mut h = String::from(
        "time_s,x_m,y_m,z_m,fx_n,fy_n,fz_n,model_fx_n,model_fy_n,model_fz_n,pc_fx_n,pc_fy_n,pc_fz_n,saturated,model_step,energy_j\n",
    );
    for s in &run.samples {
        let p = s.position_m;
        let (f, m, c) = (s.force_n, s.model_force_n, s.passivity_force_n);
        let _ = writeln!(
            h,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.time_s,
            p[0],
            p[1],
            p[2],
            f[0],
            f[1],
            f[2],
            m[0],
            m[1],
            m[2],
            c[0],
            c[1],
            c[2],
            u8::from(s.saturated),
            s.model_step,
            s.energy_j
        );
    }
    fissure::io::write_atomic(&dir.join("haptics.csv"), h.as_bytes())?;
    let mut p = String::from(
        "step,time_s,ready_s,x_m,y_m,z_m,fx_n,fy_n,fz_n,predicted_fx_n,predicted_fy_n,predicted_fz_n,s_xx,s_xy,s_xz,s_yx,s_yy,s_yz,s_zx,s_zy,s_zz,stiffness_iterations,contact_nodes,step_ms,stiffness_ms\n",
    );
    for (k, r) in run.physics.iter().enumerate() {
        // The force this step's model predicts at the next step's pose.
        let pred = run.physics.get(k + 1).map_or([f64::NAN; 3], |n| {
            let q = n.model.rotation.map_or([1.0, 0.0, 0.0, 0.0], |r| r.orientation);
            r.model.wrench_at(n.model.position_m, q, n.model.pose_time_s).0
        });
        let (x, f, s) = (r.model.position_m, r.model.force_n, r.raw_stiffness_n_per_m);
        let _ = writeln!(
            p,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.step,
            r.time_s,
            r.ready_s,
            x[0],
            x[1],
            x[2],
            f[0],
            f[1],
            f[2],
            pred[0],
            pred[1],
            pred[2],
            s[0][0],
            s[0][1],
            s[0][2],
            s[1][0],
            s[1][1],
            s[1][2],
            s[2][0],
            s[2][1],
            s[2][2],
            r.stiffness_iterations,
            r.contact_nodes,
            r.step_ms,
            r.stiffness_ms
        );
    }
    fissure::io::write_atomic(&dir.join("physics.csv"), p.as_bytes())?;
    fissure::io::write_atomic(&dir.join("summary.json"), serde_json::to_string_pretty(summary)?.as_bytes())?;
    fissure::io::write_atomic(&dir.join("force.svg"), force_svg(run, forces.0, forces.1).as_bytes())?;
    Ok(())
}

/// The force along its largest axis: the loop's samples, the physics-rate force held, and the
/// paper's 1 Hz low-pass of it.
fn force_svg(run: &HapticRun, held: &[[f64; 3]], lp: &[[f64; 3]]) -> String {
    let axis = (0..3)
        .max_by(|&a, &b| {
            let peak = |k: usize| run.samples.iter().map(|s| s.force_n[k].abs()).fold(0.0, f64::max);
            peak(a).total_cmp(&peak(b))
        })
        .unwrap_or(0);
    let held: Vec<f64> = held.iter().map(|f| f[axis]).collect();
    let t: Vec<f64> = run.samples.iter().map(|s| s.time_s).collect();
    let series: [(&str, &str, Vec<f64>); 3] = [
        ("physics-rate force, held (50 Hz)", "#999999", held),
        ("paper's 1 Hz low-pass of it", "#d62728", lp.iter().map(|f| f[axis]).collect()),
        ("haptic loop force (1 kHz, local model)", "#1f77b4", run.samples.iter().map(|s| s.force_n[axis]).collect()),
    ];
    // The zoom: 0.2 s around the largest change of the held force.
    let jump = (1..series[0].2.len())
        .max_by(|&a, &b| {
            let d = |i: usize| (series[0].2[i] - series[0].2[i - 1]).abs();
            d(a).total_cmp(&d(b))
        })
        .unwrap_or(0);
    let (t_first, t_last) = (t.first().copied().unwrap_or(0.0), t.last().copied().unwrap_or(1.0));
    let zoom_at = t.get(jump).copied().unwrap_or(t_first);
    let zoom = ((zoom_at - 0.1).max(t_first), (zoom_at + 0.1).min(t_last));
    let (w, hgt) = (900.0, 760.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{hgt}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    let name = ["x", "y", "z"][axis];
    panel(&mut s, &t, &series, (t_first, t_last), 0.0, &format!("force {name} [N], whole run"), 3);
    panel(
        &mut s,
        &t,
        &series,
        zoom,
        340.0,
        &format!("force {name} [N], 0.2 s around the largest physics-rate jump"),
        1,
    );
    for (k, (label, colour, _)) in series.iter().enumerate() {
        let _ = writeln!(s, "<text x=\"70\" y=\"{}\" fill=\"{colour}\">{label}</text>", 700.0 + 16.0 * k as f64);
    }
    s.push_str("</svg>\n");
    s
}

/// One plot of `series` over the times `range`, 900 x 320 px from `top`; every `stride`-th
/// sample is drawn.
fn panel(
    s: &mut String,
    t: &[f64],
    series: &[(&str, &str, Vec<f64>); 3],
    range: (f64, f64),
    top: f64,
    title: &str,
    stride: usize,
) {
    let (w, h, m) = (900.0, 320.0, 60.0);
    let inside = |x: f64| x >= range.0 && x <= range.1;
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for (_, _, v) in series {
        for (&x, &y) in t.iter().zip(v) {
            if inside(x) {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    if hi - lo < 1e-12 {
        hi = lo + 1.0;
    }
    let span = (range.1 - range.0).max(1e-12);
    let px = |x: f64| m + (x - range.0) / span * (w - 2.0 * m);
    let py = |y: f64| top + h - m / 2.0 - (y - lo) / (hi - lo) * (h - 1.5 * m);
    let _ =
        writeln!(s, "<line x1=\"{m}\" y1=\"{:.1}\" x2=\"{}\" y2=\"{:.1}\" stroke=\"black\"/>", py(0.0), w - m, py(0.0));
    let _ = writeln!(s, "<line x1=\"{m}\" y1=\"{:.1}\" x2=\"{m}\" y2=\"{:.1}\" stroke=\"black\"/>", py(hi), py(lo));
    let _ = writeln!(
        s,
        "<text x=\"{m}\" y=\"{}\">{title}: {lo:.3e} to {hi:.3e}; time {:.3} to {:.3} s</text>",
        top + 20.0,
        range.0,
        range.1
    );
    for (_, colour, v) in series {
        let pts: Vec<String> = t
            .iter()
            .zip(v)
            .filter(|(x, _)| inside(**x))
            .step_by(stride)
            .map(|(&x, &y)| format!("{:.1},{:.1}", px(x), py(y)))
            .collect();
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.2\" points=\"{}\"/>",
            pts.join(" ")
        );
    }
}
