//! Ablations from configuration alone: every variant × sweep point × seed × walk of an
//! ablation file, run in parallel, resumable, and summarised as the paper's tables and
//! figures (Sec. IV, Studies 3 and 4) in a results folder. On a walk family
//! (`[walk] family = "test"`) the report adds each variant's 95 % interval over walks
//! and its paired comparison with the reference variant (`stats`).
//!
//! An ablation file names the walk (or a family and its walks' seeds), the seeds, the
//! variants (the TOML files of `configs/`) and the sweeps (one key of one variant over a
//! list of values):
//!
//! ```toml
//! name = "paper"
//! seeds = [0, 1, 2]
//! [walk]
//! builtin = "five-scenes"        # or path = "walks/mine", or family = "test"
//! [[variant]]
//! config = "../configs/imost-embedded.toml"
//! [[variant]]                    # the same config with keys changed: a candidate
//! config = "../configs/imost-embedded.toml"
//! set = { name = "working-640", "resolution.working_width" = 640 }
//! [[sweep]]
//! variant = "imost-embedded"
//! key = "memory.lambda"
//! values = [0.5, 1.0, 2.0]
//! ```
//!
//! Each run is an ordinary `imost run` whose folder holds its resolved `config.toml`;
//! a run whose folder already holds the same config and a `metrics.json` is not redone.

mod plots;
pub mod slurm;
pub mod stats;
mod summary;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use imost_core::config::PipelineConfig;
use imost_core::walk::Walk;
use imost_core::{ConfigError, Error, Result};
use indicatif::{ProgressBar, ProgressStyle};

use imost_pipeline::report::RunReport;
use imost_pipeline::{RunOptions, run, write_config_copy};

pub use plots::register_font;
pub use summary::{Summary, SummaryRow};

/// An ablation file.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationConfig {
    /// Names the results folder (`results/<name>` by default).
    pub name: String,
    /// Every run is repeated for each seed; numbers are mean ± std over them. Default [0, 1, 2].
    #[serde(default = "default_seeds")]
    pub seeds: Vec<u64>,
    pub walk: WalkSource,
    #[serde(rename = "variant")]
    pub variants: Vec<VariantEntry>,
    #[serde(default, rename = "sweep")]
    pub sweeps: Vec<Sweep>,
    /// The variant every other is compared with, pair by pair (same walk and seed).
    /// Default: the first variant.
    pub reference: Option<String>,
    /// Unlabelled pictures (paths relative to the ablation file) every run predicts after
    /// training and draws with both maps; `plots/look-at.png` shows them per variant.
    #[serde(default)]
    pub look_at: Vec<PathBuf>,
    /// The job array's resources when the ablation goes to Slurm (`--slurm`).
    #[serde(default)]
    pub slurm: slurm::SlurmConfig,
}

fn default_seeds() -> Vec<u64> {
    vec![0, 1, 2]
}

/// The walk every run streams: a walk folder, or a built-in simulated walk rendered
/// once into the results folder.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkSource {
    /// A built-in walk (`imost sim`), e.g. "five-scenes".
    pub builtin: Option<String>,
    /// A walk folder (imost-walk/1), relative to the ablation file.
    pub path: Option<PathBuf>,
    /// A walk family (`validation` or `test`, `imost sim`): every run on each of the
    /// family's walks `family_seeds`, each rendered once into `walks/` of the results.
    pub family: Option<String>,
    /// The family's walks. Default [0, 1, 2, 3, 4].
    #[serde(default = "default_family_seeds")]
    pub family_seeds: Vec<u32>,
    /// Render size of a built-in walk. Default 320×240.
    #[serde(default = "default_width")]
    pub width: u32,
    #[serde(default = "default_height")]
    pub height: u32,
    /// Frames per scene of a built-in walk, as a multiple of its plan: the demo size.
    /// Default 0.2.
    #[serde(default = "default_frames_scale")]
    pub frames_scale: f64,
    /// The same with `--full`. Default 1.0 (the whole walk).
    #[serde(default = "default_full_frames_scale")]
    pub full_frames_scale: f64,
    /// Draws of the sensor noise each built-in or family walk is rendered with (`imost
    /// sim --sensor-seed`): every run is repeated on each draw, a walk of its own in the
    /// report (`<walk>+sensor-<seed>`; 0 is the walk's own render). Default [0].
    #[serde(default = "default_sensor_seeds")]
    pub sensor_seeds: Vec<u32>,
}

fn default_family_seeds() -> Vec<u32> {
    vec![0, 1, 2, 3, 4]
}
fn default_width() -> u32 {
    320
}
fn default_height() -> u32 {
    240
}
fn default_frames_scale() -> f64 {
    0.2
}
fn default_full_frames_scale() -> f64 {
    1.0
}
fn default_sensor_seeds() -> Vec<u32> {
    vec![0]
}

/// One variant: a pipeline config file, relative to the ablation file, with keys
/// changed.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantEntry {
    pub config: PathBuf,
    /// Its name in the report. Default: the resolved config's `name`.
    pub label: Option<String>,
    /// Keys of the config to change, as a sweep's (`"memory.lambda" = 2.0`, or nested:
    /// `memory = { lambda = 2.0 }`): every value that is not a table replaces the
    /// config's at its key, tables are merged key by key. A candidate is the shipped
    /// config and what it changes, so it cannot drift from the config it departs from.
    #[serde(default)]
    pub set: toml::Table,
}

/// One key of one variant over a list of values (each value × every seed is a run).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// The variant's label.
    pub variant: String,
    /// A dotted key of the variant's TOML, e.g. "memory.lambda".
    pub key: String,
    pub values: Vec<toml::Value>,
}

impl AblationConfig {
    /// Parses an ablation file; errors name the file and the key.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let origin = path.display().to_string();
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::invalid("", e.to_string().trim_end()).from_origin(&origin))?;
        let config: Self = serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
            let key = e.path().to_string();
            ConfigError::invalid(if key == "." { "" } else { &key }, e.inner().to_string().trim_end())
                .from_origin(&origin)
        })?;
        if config.seeds.is_empty() {
            return Err(ConfigError::invalid("seeds", "give at least one seed").from_origin(&origin).into());
        }
        if config.variants.is_empty() {
            return Err(ConfigError::invalid("variant", "give at least one [[variant]]").from_origin(&origin).into());
        }
        let walk = &config.walk;
        if [walk.builtin.is_some(), walk.path.is_some(), walk.family.is_some()].iter().filter(|g| **g).count() != 1 {
            return Err(ConfigError::invalid("walk", "give exactly one of `builtin`, `path` and `family`")
                .from_origin(&origin)
                .into());
        }
        if let Some(family) = &walk.family {
            if !imost_sim::family::FAMILIES.contains(&family.as_str()) {
                return Err(ConfigError::invalid(
                    "walk.family",
                    format!("unknown family `{family}`; families: {}", imost_sim::family::FAMILIES.join(", ")),
                )
                .from_origin(&origin)
                .into());
            }
            if walk.family_seeds.is_empty() {
                return Err(ConfigError::invalid("walk.family_seeds", "give at least one walk")
                    .from_origin(&origin)
                    .into());
            }
        }
        let sensor_seeds = &config.walk.sensor_seeds;
        let repeated = sensor_seeds.iter().enumerate().find(|(i, s)| sensor_seeds[..*i].contains(s));
        let problem = match (sensor_seeds.is_empty(), repeated, &walk.path) {
            (true, _, _) => Some("give at least one sensor seed (0 is the walk's own render)".to_owned()),
            (_, Some((_, seed)), _) => Some(format!("sensor seed {seed} is given twice")),
            (_, _, Some(_)) if sensor_seeds != &[0] => Some(
                "a walk folder is not rendered, so it has only its own sensor noise: give [0] or leave it out"
                    .to_owned(),
            ),
            _ => None,
        };
        if let Some(problem) = problem {
            return Err(ConfigError::invalid("walk.sensor_seeds", problem).from_origin(&origin).into());
        }
        for (key, scale) in
            [("walk.frames_scale", config.walk.frames_scale), ("walk.full_frames_scale", config.walk.full_frames_scale)]
        {
            if !(scale.is_finite() && scale > 0.0) {
                return Err(ConfigError::invalid(key, format!("must be a positive number, found {scale}"))
                    .from_origin(&origin)
                    .into());
            }
        }
        Ok(config)
    }

    /// The walks every run is repeated on: the family's members, or the one walk, each
    /// under every sensor seed (`<walk>+sensor-<seed>` but for seed 0).
    pub fn walk_names(&self) -> Vec<String> {
        self.walks().into_iter().map(|(name, sensor_seed)| imost_sim::sensor_walk_name(&name, sensor_seed)).collect()
    }

    /// [`Self::walk_names`] as (the walk to render, its sensor seed); a walk folder has
    /// seed 0 (it is not rendered).
    fn walks(&self) -> Vec<(String, u32)> {
        let walk = &self.walk;
        let rendered = |names: Vec<String>| -> Vec<(String, u32)> {
            names.iter().flat_map(|name| walk.sensor_seeds.iter().map(move |&s| (name.clone(), s))).collect()
        };
        match (&walk.family, &walk.builtin, &walk.path) {
            (Some(family), _, _) => rendered(walk.family_seeds.iter().map(|seed| format!("{family}-{seed}")).collect()),
            (None, Some(name), _) => rendered(vec![name.clone()]),
            (None, None, path) => vec![(path.as_ref().map(|p| p.display().to_string()).unwrap_or_default(), 0)],
        }
    }
}

/// How `imost ablate` runs.
#[derive(Debug, Clone)]
pub struct AblationOptions {
    /// The results folder.
    pub out: PathBuf,
    /// Runs at once. The numbers do not depend on it; frames per second do.
    pub jobs: usize,
    /// The whole walk (`walk.full_frames_scale`) instead of the demo size.
    pub full: bool,
    pub quiet: bool,
    /// Pictures to look at beside the file's `look_at` (`--look-at`).
    pub look_at: Vec<PathBuf>,
    /// The fetched texture folder (`--textures`): a family's walks are then made of the
    /// fetched set ([`imost_sim::TextureSet::Fetched`]).
    pub textures: Option<PathBuf>,
}

impl AblationOptions {
    /// The texture set `walk`'s walks are made of: the fetched one for a family's walks
    /// when `--textures` is given, else the built-in one.
    pub fn texture_set(&self, walk: &WalkSource) -> imost_sim::TextureSet {
        match &self.textures {
            Some(_) if walk.family.is_some() => imost_sim::TextureSet::Fetched,
            _ => imost_sim::TextureSet::Builtin,
        }
    }
}

/// One planned run.
#[derive(Debug, Clone)]
pub struct PlannedRun {
    pub variant: String,
    /// "base", or "key=value" for a sweep point.
    pub point: String,
    /// The swept key and its value as a number, for plots against it.
    pub sweep: Option<(String, f64)>,
    pub seed: u64,
    /// The walk, by its index in [`AblationConfig::walk_names`], and its name.
    pub walk: usize,
    pub walk_name: String,
    /// The resolved pipeline config.
    pub config_text: String,
    /// The run's folder inside the results folder.
    pub dir: PathBuf,
}

/// A finished run and whether this invocation ran it or found it done.
#[derive(Debug, Clone)]
pub struct FinishedRun {
    pub plan: PlannedRun,
    pub report: RunReport,
    pub reused: bool,
}

/// Expands the ablation into runs, in a fixed order (variants in file order, then their
/// sweep points, then seeds, then walks). Every resolved config is parsed and built here,
/// so a bad key fails before any run starts.
pub fn plan(config: &AblationConfig, ablation_dir: &Path, out: &Path) -> Result<Vec<PlannedRun>> {
    let walk_names = config.walk_names();
    let mut runs = Vec::new();
    let mut labels = Vec::new();
    for variant in &config.variants {
        let path = ablation_dir.join(&variant.config);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let origin = path.display().to_string();
        let mut base: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| ConfigError::invalid("", e.to_string().trim_end()).from_origin(&origin))?;
        let parsed = PipelineConfig::from_toml(&text, &origin)?;
        let mut changed = Vec::new();
        leaves(&variant.set, "", &mut changed);
        for (key, value) in changed {
            if key == "seed" {
                return Err(Error::InvalidInput(format!(
                    "`set` of the variant of {origin}: `seed` comes from the ablation's `seeds`"
                )));
            }
            set_key(&mut base, &key, value).map_err(|message| {
                Error::InvalidInput(format!("`set` of the variant of {origin}: key `{key}`: {message}"))
            })?;
        }
        let name = match base.get("name") {
            Some(toml::Value::String(name)) => name.clone(),
            _ => parsed.name.clone(),
        };
        let label = variant.label.clone().unwrap_or(name);
        if labels.contains(&label) {
            return Err(Error::InvalidInput(format!("two variants are labelled `{label}`; give one a `label`")));
        }
        labels.push(label.clone());
        let mut points: Vec<SweepPoint> = vec![("base".to_owned(), None, base.clone())];
        for sweep in config.sweeps.iter().filter(|s| s.variant == label) {
            for value in &sweep.values {
                let mut table = base.clone();
                set_key(&mut table, &sweep.key, value.clone())
                    .map_err(|message| Error::InvalidInput(format!("sweep `{}` of `{label}`: {message}", sweep.key)))?;
                let number = value.as_float().or_else(|| value.as_integer().map(|i| i as f64));
                let point = format!("{}={}", sweep.key, value);
                points.push((point, number.map(|n| (sweep.key.clone(), n)), table));
            }
        }
        for (point, sweep, table) in points {
            for &seed in &config.seeds {
                let mut table = table.clone();
                table.insert("seed".to_owned(), toml::Value::Integer(seed as i64));
                let config_text = toml::to_string(&table)
                    .map_err(|e| Error::InvalidInput(format!("cannot write the config of `{label}`: {e}")))?;
                let run_origin = format!("{origin} ({point}, seed {seed})");
                PipelineConfig::from_toml(&config_text, &run_origin)?
                    .build()
                    .map_err(|e| e.from_origin(&run_origin))?;
                for (walk, walk_name) in walk_names.iter().enumerate() {
                    // A sweep value equal to the base config is the same run: share its folder.
                    let same = |r: &&PlannedRun| r.config_text == config_text && r.walk == walk;
                    let dir = match runs.iter().find(same) {
                        Some(same) => same.dir.clone(),
                        None => {
                            // One walk keeps the layout of single-walk results folders.
                            let runs_dir = match walk_names.len() {
                                1 => out.join("runs"),
                                _ => out.join("runs").join(file_part(walk_name)),
                            };
                            runs_dir.join(file_part(&label)).join(file_part(&point)).join(format!("seed-{seed}"))
                        }
                    };
                    runs.push(PlannedRun {
                        variant: label.clone(),
                        point: point.clone(),
                        sweep: sweep.clone(),
                        seed,
                        walk,
                        walk_name: walk_name.clone(),
                        config_text: config_text.clone(),
                        dir,
                    });
                }
            }
        }
    }
    if let Some(reference) = config.reference.as_ref().filter(|r| !labels.contains(r)) {
        return Err(Error::InvalidInput(format!(
            "`reference` names the variant `{reference}`, which is not in the ablation; variants: {}",
            labels.join(", ")
        )));
    }
    for sweep in &config.sweeps {
        if !labels.contains(&sweep.variant) {
            return Err(Error::InvalidInput(format!(
                "a sweep names the variant `{}`, which is not in the ablation; variants: {}",
                sweep.variant,
                labels.join(", ")
            )));
        }
    }
    Ok(runs)
}

/// A point of a variant: its label, the swept key and value, and its config table.
type SweepPoint = (String, Option<(String, f64)>, toml::Table);

/// Sets a dotted key (`memory.lambda`) in a TOML table, creating missing tables.
fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> std::result::Result<(), String> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().filter(|p| !p.is_empty()).ok_or_else(|| "an empty key".to_owned())?;
    let mut current = table;
    for part in parts {
        let entry = current.entry(part.to_owned()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        current = entry.as_table_mut().ok_or_else(|| format!("`{part}` is not a table"))?;
    }
    current.insert(last.to_owned(), value);
    Ok(())
}

/// Every value of `table` that is not a table, under its dotted key (`prefix` first).
fn leaves(table: &toml::Table, prefix: &str, out: &mut Vec<(String, toml::Value)>) {
    for (key, value) in table {
        let key = if prefix.is_empty() { key.clone() } else { format!("{prefix}.{key}") };
        match value {
            toml::Value::Table(inner) => leaves(inner, &key, out),
            value => out.push((key, value.clone())),
        }
    }
}

/// A label as a folder name.
fn file_part(label: &str) -> String {
    label.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.=".contains(c) { c } else { '_' }).collect()
}

/// What one `imost ablate` did.
#[derive(Debug, Clone)]
pub struct AblationOutcome {
    pub summary: Summary,
    /// Every run, in plan order.
    pub runs: Vec<FinishedRun>,
}

impl AblationOutcome {
    /// Runs this invocation did (the rest were found finished).
    pub fn ran(&self) -> usize {
        self.runs.iter().filter(|r| !r.reused).count()
    }
}

/// Runs the ablation in `ablation_file` and writes the results folder. Runs already in
/// the folder with the same config are reused.
pub fn ablate(ablation_file: &Path, options: &AblationOptions) -> Result<AblationOutcome> {
    let config = AblationConfig::from_file(ablation_file)?;
    let dir = ablation_dir(ablation_file);
    std::fs::create_dir_all(&options.out).map_err(|e| Error::io(&options.out, e))?;
    let planned = plan(&config, dir, &options.out)?;
    let walks = prepare_walks(&config, dir, options)?
        .iter()
        .map(|walk_dir| Walk::open(walk_dir))
        .collect::<Result<Vec<_>>>()?;
    let look_at = look_at_of(&config, dir, options);
    let finished = execute(&walks, planned, options, &look_at)?;
    let summary = Summary::new(&config, &walks, &finished, options);
    summary.write(&options.out, &finished)?;
    plots::write_all(&options.out, &summary, &finished)?;
    Ok(AblationOutcome { summary, runs: finished })
}

/// The walks' folders, in [`AblationConfig::walk_names`] order: the given one, or the
/// built-in walk rendered into `out/walk`, or the family's walks into `out/walks/<name>`.
fn prepare_walks(config: &AblationConfig, ablation_dir: &Path, options: &AblationOptions) -> Result<Vec<PathBuf>> {
    (0..config.walk_names().len()).map(|walk| prepare_walk(config, ablation_dir, options, walk)).collect()
}

/// The folder of walk `walk` (an index into [`AblationConfig::walk_names`]), rendered
/// first if it is a built-in or family walk not rendered yet.
fn prepare_walk(
    config: &AblationConfig,
    ablation_dir: &Path,
    options: &AblationOptions,
    walk: usize,
) -> Result<PathBuf> {
    let source = &config.walk;
    if let Some(path) = &source.path {
        return Ok(ablation_dir.join(path));
    }
    if let (Some(_), Some(dir)) = (&source.family, &options.textures) {
        imost_sim::family::check_fetched_textures(dir)?;
    }
    let walks = config.walks();
    let (name, sensor_seed) = &walks[walk];
    // One built-in walk keeps the layout of single-walk results folders.
    if source.family.is_none() && walks.len() == 1 {
        return render_walk(source, name, *sensor_seed, &options.out.join("walk"), options);
    }
    let folder = options.out.join("walks");
    std::fs::create_dir_all(&folder).map_err(|e| Error::io(&folder, e))?;
    render_walk(source, name, *sensor_seed, &folder.join(imost_sim::sensor_walk_name(name, *sensor_seed)), options)
}

/// Which runs of the plan `--task` and `--shard` run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// The run of this index in the plan (`--task i`).
    Task(usize),
    /// Every run whose index leaves `index` when divided by `count` (`--shard i/n`).
    Shard { index: usize, count: usize },
}

impl Selection {
    /// Whether run `i` of the plan is selected.
    pub fn selects(&self, i: usize) -> bool {
        match *self {
            Self::Task(task) => i == task,
            Self::Shard { index, count } => i % count == index,
        }
    }
}

/// The ablation's plan (`imost ablate --plan`): every run, in the order of [`plan`], with
/// its folder in `options.out`. Deterministic: the same file gives the same list.
pub fn plan_of(ablation_file: &Path, options: &AblationOptions) -> Result<Vec<PlannedRun>> {
    let config = AblationConfig::from_file(ablation_file)?;
    plan(&config, ablation_dir(ablation_file), &options.out)
}

/// The folder an ablation file's paths are relative to.
fn ablation_dir(ablation_file: &Path) -> &Path {
    ablation_file.parent().unwrap_or_else(|| Path::new("."))
}

/// The pictures every run looks at: the file's `look_at` and `--look-at`.
fn look_at_of(config: &AblationConfig, ablation_dir: &Path, options: &AblationOptions) -> Vec<PathBuf> {
    config.look_at.iter().map(|p| ablation_dir.join(p)).chain(options.look_at.clone()).collect()
}

/// A run's failure, naming the run.
fn run_failed(plan: &PlannedRun, error: &Error) -> Error {
    Error::InvalidInput(format!(
        "run {} / {} / seed {} / walk {} failed: {error}",
        plan.variant, plan.point, plan.seed, plan.walk_name
    ))
}

/// Runs the runs `selection` picks (`--task`, `--shard`), rendering only the walks they
/// need, and writes no report (`--merge` does, once every part has run). A run found
/// finished is not redone. Returns the selected runs in plan order.
pub fn ablate_part(ablation_file: &Path, options: &AblationOptions, selection: Selection) -> Result<Vec<FinishedRun>> {
    let config = AblationConfig::from_file(ablation_file)?;
    let dir = ablation_dir(ablation_file);
    let planned = plan(&config, dir, &options.out)?;
    let runs = planned.len();
    let selected: Vec<PlannedRun> =
        planned.into_iter().enumerate().filter(|(i, _)| selection.selects(*i)).map(|(_, run)| run).collect();
    if let Selection::Task(task) = selection
        && selected.is_empty()
    {
        return Err(Error::InvalidInput(format!(
            "{}: --task {task} is past the plan's last run ({runs} runs; see --plan)",
            ablation_file.display(),
        )));
    }
    std::fs::create_dir_all(&options.out).map_err(|e| Error::io(&options.out, e))?;
    // Only the walks the selected runs need; the rest are left for their own tasks.
    let mut walks: Vec<Option<Walk>> = (0..config.walk_names().len()).map(|_| None).collect();
    for run in &selected {
        if walks[run.walk].is_none() {
            walks[run.walk] = Some(Walk::open(&prepare_walk(&config, dir, options, run.walk)?)?);
        }
    }
    let look_at = look_at_of(&config, dir, options);
    let mut finished = Vec::with_capacity(selected.len());
    for run in selected {
        let Some(walk) = &walks[run.walk] else { continue };
        let report = match finished_before(&run, &look_at) {
            Some(report) => FinishedRun { plan: run, report, reused: true },
            None => {
                let report = run_one(walk, &run, &look_at).map_err(|error| run_failed(&run, &error))?;
                FinishedRun { plan: run, report, reused: false }
            }
        };
        finished.push(report);
    }
    Ok(finished)
}

/// What `--merge` found: the report of the finished runs, and the plan's runs that are
/// not finished with their index and what their folder shows.
#[derive(Debug)]
pub struct MergeOutcome {
    pub outcome: AblationOutcome,
    pub unfinished: Unfinisheds,
}

/// The plan's unfinished runs: index, run, and what its folder shows.
pub type Unfinisheds = Vec<(usize, PlannedRun, Unfinished)>;

/// The plan's runs found finished in `options.out`, and the others with their index.
fn progress(config: &AblationConfig, dir: &Path, options: &AblationOptions) -> Result<(Vec<FinishedRun>, Unfinisheds)> {
    let look_at = look_at_of(config, dir, options);
    let mut finished = Vec::new();
    let mut unfinished = Vec::new();
    for (i, run) in plan(config, dir, &options.out)?.into_iter().enumerate() {
        match finished_before(&run, &look_at) {
            Some(report) => finished.push(FinishedRun { plan: run, report, reused: true }),
            None => {
                let started = std::fs::read_to_string(run.dir.join("config.toml")).is_ok_and(|c| c == run.config_text);
                unfinished.push((i, run, if started { Unfinished::Failed } else { Unfinished::Missing }));
            }
        }
    }
    Ok((finished, unfinished))
}

/// The plan's runs not finished in `options.out` (what `--resubmit` submits again).
pub fn unfinished_runs(ablation_file: &Path, options: &AblationOptions) -> Result<Unfinisheds> {
    let config = AblationConfig::from_file(ablation_file)?;
    Ok(progress(&config, ablation_dir(ablation_file), options)?.1)
}

/// Why a planned run is not in a merge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unfinished {
    /// No folder, or one of another config: never started here.
    Missing,
    /// Its folder holds its config but no metrics: it failed, was killed or still runs.
    Failed,
}

impl std::fmt::Display for Unfinished {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Missing => "missing (never started)",
            Self::Failed => "failed or still running (its config, no metrics)",
        })
    }
}

/// `imost ablate --merge`: writes `report.md`, the CSVs, the JSON and the plots from the
/// runs found finished in `options.out`, as a local ablation does, and names the rest.
/// Runs nothing; renders a walk only if no task rendered it.
pub fn merge(ablation_file: &Path, options: &AblationOptions) -> Result<MergeOutcome> {
    let config = AblationConfig::from_file(ablation_file)?;
    let dir = ablation_dir(ablation_file);
    let (finished, unfinished) = progress(&config, dir, options)?;
    if finished.is_empty() {
        return Err(Error::InvalidInput(format!(
            "{}: no finished run to merge (run the tasks first; see --plan)",
            options.out.display()
        )));
    }
    let walks = prepare_walks(&config, dir, options)?
        .iter()
        .map(|walk_dir| Walk::open(walk_dir))
        .collect::<Result<Vec<_>>>()?;
    let summary = Summary::new(&config, &walks, &finished, options);
    summary.write(&options.out, &finished)?;
    plots::write_all(&options.out, &summary, &finished)?;
    Ok(MergeOutcome { outcome: AblationOutcome { summary, runs: finished }, unfinished })
}

/// The built-in walk `name` rendered into `walk_dir` (once; a folder rendered with other
/// settings is an error, never overwritten).
fn render_walk(
    source: &WalkSource,
    name: &str,
    sensor_seed: u32,
    walk_dir: &Path,
    options: &AblationOptions,
) -> Result<PathBuf> {
    let scale = if options.full { source.full_frames_scale } else { source.frames_scale };
    let mut stamp = format!(
        "builtin = {name:?}\nwidth = {}\nheight = {}\nframes_scale = {scale}\nprobes = true\n",
        source.width, source.height
    );
    // A stamp without the line is of the walk's own noise, as before sensor seeds existed.
    if sensor_seed != 0 {
        stamp.push_str(&format!("sensor_seed = {sensor_seed}\n"));
    }
    // A stamp without the line is of the built-in set, as before the fetched one existed.
    let textures = options.texture_set(source);
    if textures == imost_sim::TextureSet::Fetched {
        stamp.push_str("textures = \"fetched\"\n");
    }
    let walk_dir = walk_dir.to_owned();
    let stamp_path = walk_dir.with_extension("stamp.toml");
    if walk_dir.join("walk.toml").is_file() {
        let found = std::fs::read_to_string(&stamp_path).unwrap_or_default();
        if found == stamp {
            return Ok(walk_dir);
        }
        return Err(Error::InvalidInput(format!(
            "{} holds a walk rendered with other settings ({}); give another --out or remove it",
            walk_dir.display(),
            stamp_path.display()
        )));
    }
    // Tasks of one ablation may start at once on a shared file system (`--task`): each
    // renders into a folder of its own, writes the stamp, then renames; the first rename
    // wins and the others find the walk there, stamped, and drop theirs.
    static RENDERS: AtomicUsize = AtomicUsize::new(0);
    let render = RENDERS.fetch_add(1, Ordering::SeqCst);
    let staging = walk_dir.with_extension(format!("rendering-{}-{render}", std::process::id()));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
    }
    imost_sim::builtin_walk_with(name, textures)?
        .scaled(source.width, source.height, scale)
        .with_sensor_seed(sensor_seed)
        .render(&staging, options.textures.as_deref())?;
    imost_pipeline::report::write_atomically(&stamp_path, stamp.as_bytes())?;
    if let Err(error) = std::fs::rename(&staging, &walk_dir) {
        let rendered_by_another = walk_dir.join("walk.toml").is_file()
            && std::fs::read_to_string(&stamp_path).is_ok_and(|found| found == stamp);
        std::fs::remove_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
        if !rendered_by_another {
            return Err(Error::io(&walk_dir, error));
        }
    }
    Ok(walk_dir)
}

/// Runs what is not yet done, `options.jobs` at a time, and returns every run in plan
/// order. A failing run does not stop the others; the first failure is returned after
/// all have finished, and every finished run stays on disk.
fn execute(
    walks: &[Walk],
    planned: Vec<PlannedRun>,
    options: &AblationOptions,
    look_at: &[PathBuf],
) -> Result<Vec<FinishedRun>> {
    let slots: Vec<Mutex<Option<Result<FinishedRun>>>> = planned.iter().map(|_| Mutex::new(None)).collect();
    let mut pending = Vec::new();
    for (i, plan) in planned.iter().enumerate() {
        if planned[..i].iter().any(|earlier| earlier.dir == plan.dir) {
            continue; // the same run as an earlier one; filled in below
        }
        match finished_before(plan, look_at) {
            Some(report) => {
                *lock(&slots[i]) = Some(Ok(FinishedRun { plan: plan.clone(), report, reused: true }));
            }
            None => pending.push(i),
        }
    }
    let bar = if options.quiet { ProgressBar::hidden() } else { ProgressBar::new(pending.len() as u64) };
    if let Ok(style) = ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} runs, eta {eta} ({wide_msg})") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message("ablate");
    let next = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for _ in 0..options.jobs.max(1).min(pending.len().max(1)) {
            scope.spawn(|| {
                while let Some(&i) = pending.get(next.fetch_add(1, Ordering::SeqCst)) {
                    let plan = &planned[i];
                    let outcome = run_one(&walks[plan.walk], plan, look_at).map(|report| FinishedRun {
                        plan: plan.clone(),
                        report,
                        reused: false,
                    });
                    *lock(&slots[i]) = Some(outcome);
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    for (i, plan) in planned.iter().enumerate() {
        if let Some(first) = planned[..i].iter().position(|earlier| earlier.dir == plan.dir) {
            let shared = lock(&slots[first]).as_ref().map(|outcome| match outcome {
                Ok(run) => Ok(FinishedRun { plan: plan.clone(), report: run.report.clone(), reused: run.reused }),
                Err(error) => Err(Error::InvalidInput(error.to_string())),
            });
            *lock(&slots[i]) = shared;
        }
    }
    let mut finished = Vec::with_capacity(planned.len());
    let mut first_error = None;
    for (slot, plan) in slots.into_iter().zip(&planned) {
        match slot.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner) {
            Some(Ok(run)) => finished.push(run),
            Some(Err(error)) => {
                first_error.get_or_insert(run_failed(plan, &error));
            }
            None => {}
        }
    }
    match first_error {
        Some(error) => Err(error),
        None => Ok(finished),
    }
}

fn lock<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The report of a run done before with the same config and as many pictures looked at,
/// if any.
fn finished_before(plan: &PlannedRun, look_at: &[PathBuf]) -> Option<RunReport> {
    let config = std::fs::read_to_string(plan.dir.join("config.toml")).ok()?;
    if config != plan.config_text {
        return None;
    }
    let metrics = std::fs::read_to_string(plan.dir.join("metrics.json")).ok()?;
    let report: RunReport = serde_json::from_str(&metrics).ok()?;
    (report.look_at.len() == look_at.len()).then_some(report)
}

fn run_one(walk: &Walk, plan: &PlannedRun, look_at: &[PathBuf]) -> Result<RunReport> {
    // A half-finished run from an interrupted ablation leaves no metrics.json; start clean.
    let metrics = plan.dir.join("metrics.json");
    if metrics.exists() {
        std::fs::remove_file(&metrics).map_err(|e| Error::io(&metrics, e))?;
    }
    let origin = format!("{} ({}, seed {})", plan.variant, plan.point, plan.seed);
    let config = PipelineConfig::from_toml(&plan.config_text, &origin)?;
    write_config_copy(&plan.dir, &plan.config_text)?;
    run(&config, walk, &RunOptions { look_at: look_at.to_vec(), ..RunOptions::quiet(plan.dir.clone()) })
}
