//! `fleet robots`: hosts simulated robots of a `Remote` scene's task as remote robots — each
//! joins the fleet with its key and answers its commands until the run is over — for tests,
//! demonstrations and load.

use std::path::PathBuf;

use anyhow::bail;
use fleet_remote::RemoteEnvironment;
use fleet_remote::link::SoloBody;
use fleet_robot::{Host, HostOptions};

use fleet_driver::scene::ResolvedScene;

use super::SceneOverrides;

/// Which of a scene's robots to host, and where the fleet is.
#[derive(Clone, Debug, Default)]
pub struct RobotsOptions {
    /// The fleet's endpoint [default: the scene's `listen`].
    pub connect: Option<String>,
    /// The first robot's index.
    pub first: usize,
    /// How many robots [default: from `first` to the last].
    pub robots: Option<usize>,
    /// Give up when no fleet welcomed them within this many seconds [default: wait].
    pub join_timeout: Option<f64>,
    /// The robots' keys file [default: where the scene's `keys` says].
    pub keys: Option<std::path::PathBuf>,
    /// The certificates the robots show a fleet at a `tls/` endpoint.
    pub tls: Option<fleet_robot::RobotTls>,
    /// Print nothing but errors.
    pub quiet: bool,
}

/// Hosts robots `first … first + robots − 1` of `resolved` (a `Remote` scene) until the fleet
/// says its run is over.
pub fn host(resolved: &ResolvedScene, options: &RobotsOptions) -> anyhow::Result<()> {
    let scene = &resolved.scene;
    let Some(config) = scene.environment.config::<RemoteEnvironment>() else {
        bail!(
            "{}: environment: `fleet robots` hosts the robots of a Remote scene; this scene's environment is {}",
            resolved.path.display(),
            scene.environment.name()
        );
    };
    if config.task.name()
        == <fleet_remote::SpacesOnly as fleet_framework::Named<fleet_framework::Environments>>::NAME
    {
        bail!(
            "{}: environment.task: the task is Spaces, robots of your own that nothing here simulates: connect them with the fleet-robot crate or the Python client (README, \"Your own robots\")",
            resolved.path.display()
        );
    }
    let n = scene.fleet.robots;
    let count = options.robots.unwrap_or(n.saturating_sub(options.first));
    if count == 0 || options.first + count > n {
        bail!("--first {} --robots {count}: the fleet has robots 0 to {}", options.first, n - 1);
    }
    let (keys, place) = match (&options.keys, &config.tokens) {
        (Some(path), _) => (fleet_remote::Keys::read(path, n)?, path.display().to_string()),
        (None, Some(keys)) => ((**keys).clone(), config.keys.describe()),
        (None, None) => bail!(
            "{}: environment.keys: the fleet generates its robots' keys for each run; give the run's file with --keys (the fleet prints its path: `robots' keys: DIR.keys`)",
            resolved.path.display()
        ),
    };
    let endpoint = options.connect.clone().unwrap_or_else(|| config.listen.clone());
    let host_options = HostOptions {
        join_timeout: options.join_timeout.map(std::time::Duration::from_secs_f64),
        tls: options.tls.clone(),
        ..HostOptions::default()
    };
    let mut host = Host::connect(&endpoint, &config.name, host_options)?;
    for i in options.first..options.first + count {
        let Some(key) = keys.0.get(&i) else {
            bail!("robot {i} has no key in {place}");
        };
        host.robot(i, key.clone());
    }
    if !options.quiet {
        eprintln!(
            "hosting robots {} to {} of fleet \"{}\" ({}), connecting to {endpoint}",
            options.first,
            options.first + count - 1,
            config.name,
            config.task.name()
        );
    }
    let task = config.task.clone();
    let report = host.run(&mut |_, seed| Box::new(SoloBody::new(task.solo(seed))))?;
    if !options.quiet || report.ended != fleet_robot::Ended::Finished || !report.refused.is_empty() {
        eprintln!("{report}");
    }
    // A host whose robots did not all take part to the end, or that did not hear the end, says
    // so by its status too.
    match (&report.ended, report.refused.is_empty()) {
        (fleet_robot::Ended::Finished, true) => Ok(()),
        (fleet_robot::Ended::Finished, false) => {
            bail!("{} of the host's robots were refused", report.refused.len())
        }
        (fleet_robot::Ended::FleetGone, _) => {
            bail!("the fleet at {endpoint} went away before saying the run was over")
        }
    }
}

#[derive(clap::Args)]
pub(super) struct RobotsArgs {
    /// The Remote scene file (.ron).
    scene: PathBuf,
    /// The fleet's zenoh endpoint [default: the scene's `environment.listen`].
    #[arg(long, value_name = "ENDPOINT")]
    connect: Option<String>,
    /// How many robots [default: from --first to the last].
    #[arg(long, value_name = "K")]
    robots: Option<usize>,
    /// The first robot's index.
    #[arg(long, value_name = "I", default_value_t = 0)]
    first: usize,
    /// Give up when no fleet welcomed the robots within this many seconds [default: wait].
    #[arg(long, value_name = "SECONDS")]
    join_timeout: Option<f64>,
    /// The robots' keys file (`robot key` per line) [default: where the scene's `keys`
    /// says; a scene whose keys are `Generated` needs the run's file, which the fleet prints].
    #[arg(long, value_name = "FILE")]
    keys: Option<PathBuf>,
    /// With a `tls/` endpoint: the authority that signed the fleet's certificate and the
    /// robots' (PEM).
    #[arg(long, value_name = "FILE", requires_all = ["certificate", "private_key"])]
    root_ca: Option<PathBuf>,
    /// With a `tls/` endpoint: the robots' certificate, signed by --root-ca (PEM).
    #[arg(long, value_name = "FILE", requires = "root_ca")]
    certificate: Option<PathBuf>,
    /// With a `tls/` endpoint: the certificate's private key (PEM). The three are read in place
    /// of the scene's `tls`, the fleet's own files, which this host does not need.
    #[arg(long, value_name = "FILE", requires = "root_ca")]
    private_key: Option<PathBuf>,
    #[command(flatten)]
    overrides: SceneOverrides,
    /// Print nothing but errors.
    #[arg(long, short)]
    quiet: bool,
}

pub(super) fn run(args: RobotsArgs) -> anyhow::Result<()> {
    let RobotsArgs {
        scene,
        connect,
        robots,
        first,
        join_timeout,
        keys,
        root_ca,
        certificate,
        private_key,
        overrides,
        quiet,
    } = args;
    if let Some(s) = join_timeout {
        anyhow::ensure!(s.is_finite() && s > 0.0, "--join-timeout {s}: a number of seconds above 0");
    }
    let tls = match (root_ca, certificate, private_key) {
        (Some(root_ca), Some(certificate), Some(private_key)) => {
            Some(fleet_robot::RobotTls { root_ca, certificate, private_key })
        }
        _ => None,
    };
    let mut overrides = overrides.list();
    // The endpoint, read before the scene is checked: on the robots' side the scene's `tls`
    // names the fleet's own files, which this host neither has nor needs.
    let unchecked: fleet_driver::Scene =
        fleet_driver::registry::scoped(|| fleet_framework::scene::load(&scene, &overrides))?;
    let listen = unchecked.environment.config::<RemoteEnvironment>().map(|remote| remote.listen.clone());
    match (&tls, listen) {
        (Some(_), Some(listen)) if !listen.starts_with("tls/") => bail!(
            "--root-ca, --certificate, --private-key: certificates are for a `tls/` endpoint; {} listens at {listen}",
            scene.display()
        ),
        (None, Some(listen)) if listen.starts_with("tls/") => bail!(
            "{}: {listen} is a TLS endpoint: the robots need a certificate the fleet's authority signed (--root-ca, --certificate, --private-key)",
            scene.display()
        ),
        (Some(tls), Some(_)) => overrides.push(robots_side_tls(tls)?),
        _ => {}
    }
    let resolved = fleet_driver::scene::load(&scene, &overrides)?;
    let options = RobotsOptions { connect, first, robots, join_timeout, keys, tls, quiet };
    host(&resolved, &options)?;
    Ok(())
}

/// The scene's `tls` as the robots' side reads it: their own certificates, given on the command
/// line, in place of the fleet's. The fleet's private key stays on the fleet's machine, and the
/// scene's checks (the files readable, a private key its owner's alone beyond loopback) apply to
/// the files this host will use.
fn robots_side_tls(tls: &fleet_robot::RobotTls) -> anyhow::Result<String> {
    let file = |flag: &str, path: &std::path::Path| -> anyhow::Result<String> {
        std::fs::File::open(path)
            .map_err(|e| anyhow::anyhow!("{flag} {}: cannot read it: {e}", path.display()))?;
        let full = std::path::absolute(path)?;
        let text = full.to_str().ok_or_else(|| anyhow::anyhow!("{flag} {}: not UTF-8", full.display()))?;
        // A Rust string literal is a RON one.
        Ok(format!("{text:?}"))
    };
    Ok(format!(
        "environment.tls=Some((root_ca: {}, certificate: {}, private_key: {}))",
        file("--root-ca", &tls.root_ca)?,
        file("--certificate", &tls.certificate)?,
        file("--private-key", &tls.private_key)?
    ))
}
