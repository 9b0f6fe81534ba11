//! Command-line arguments (clap derive). Doc comments here are the `--help` text; the
//! commands themselves live in `commands/`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use koala_localize::Method;
use koala_scenarios::synth::Shard;
use koala_synth::RobotPose;
pub use parsers::{MethodList, SimFrom};
use parsers::{Region, at_least_one, job_count, method_list, one_method, pose, region, shard};
pub use train::*;

mod parsers;
mod sweep;
pub use sweep::SweepArgs;
#[cfg(test)]
mod tests;
mod train;

/// koala: a floor-camera simulator and the KOALA kidnapped-robot localization framework.
#[derive(Debug, Parser)]
#[command(name = "koala", version, about, long_about = None)]
pub struct Cli {
    /// Print machine-readable JSON instead of tables and progress bars.
    #[arg(long, global = true)]
    pub json: bool,

    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The koala commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate a synthetic dataset (one MCAP file or folder per run) from a scenario.
    Synth(SynthArgs),
    /// Render one frame (or its masks, or the ideal floor) at a pose, for pictures and debugging.
    Render(RenderArgs),
    /// List and show scenarios.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Build a KOALA map from mapping datasets (MCAP files or folders with recorded poses).
    Map(MapArgs),
    /// Localize every frame of datasets against a map, with no prior: one prediction per frame.
    Localize(LocalizeArgs),
    /// Evaluate predictions against the datasets' ground truth with the paper's metrics.
    Eval(EvalArgs),
    /// Synthesise, map, localize and evaluate a scenario in one go, in memory.
    Run(RunArgs),
    /// Robustness sweeps: run a scenario once per value of a field (`--set FIELD=v1,v2,…`, or
    /// a named `--sweep`) with every method; a table and a plot of TSR, PSR and error against
    /// the value, one line per method.
    Sweep(SweepArgs),
    /// Benchmarks: `koala bench` times the whole path (camera, `koala synth`, SEG and SIM on
    /// every backend, SIFT and CenSure against OpenCV, kNN, RANSAC, one frame end to end, map
    /// building) in one table, then sets issue 12's throughput targets against it (met, or
    /// missed by how much, and where the time goes); `koala bench knn` compares kNN indexes
    /// (build time, latency, recall).
    Bench(BenchArgs),
    /// The paper's Figure 8 from reports already written: TSR per method and area as grouped
    /// bars (SVG), and the same reports as one markdown table.
    Chart(ChartArgs),
    /// List the detector-descriptor methods and the model files each needs.
    Methods(ModelArgs),
    /// Train the SEG or a SIM network on synthetic data (export, then the `train/` Python
    /// trainer), or only export its training data.
    #[command(subcommand)]
    Train(TrainCommand),
}

/// Where the learned methods' ONNX models are.
#[derive(Debug, Args)]
pub struct ModelArgs {
    /// Folder with `seg.onnx` and `sim-*.onnx` (default: `$KOALA_MODELS`, else `./models`,
    /// else the models shipped in the source tree this binary was built from).
    #[arg(long)]
    pub models: Option<PathBuf>,
}

/// `koala map`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct MapArgs {
    /// `koala map merge`: join the parts of a sharded map.
    #[command(subcommand)]
    pub command: Option<MapCommand>,
    /// Mapping datasets: MCAP files or folders (with `--shard`, all of them, in the same order
    /// in every shard).
    #[arg(long, num_args = 1.., required_unless_present = "from_floor", conflicts_with = "from_floor")]
    pub dataset: Vec<PathBuf>,
    /// Build the map straight from `--scenario`'s floor model instead of from datasets: a grid
    /// of views rendered over the region, the method's keypoints of each kept once, one member
    /// each (a test bed's map, for stress tests; reports name it; docs/from-floor-maps.md).
    #[arg(long, requires = "scenario", conflicts_with = "frame_step")]
    pub from_floor: bool,
    /// With `--from-floor`: the scenario (built-in name or TOML path) whose floor and camera
    /// are mapped.
    #[arg(long, requires = "from_floor")]
    pub scenario: Option<String>,
    /// With `--from-floor`: the region mapped, `x_min,y_min,x_max,y_max` in metres (default:
    /// the union of the scenario's mapping rectangles).
    #[arg(long, requires = "from_floor", allow_hyphen_values = true, value_parser = region)]
    pub region: Option<Region>,
    /// With `--from-floor`: keep finished chunks of views in this folder and read them back
    /// when the command runs again (after a kill, or after `--shard` runs filled it), so
    /// nothing is rendered twice; a folder made for another map is refused. With `--shard`,
    /// `--out` is that folder.
    #[arg(long, requires = "from_floor", conflicts_with = "shard")]
    pub checkpoints: Option<PathBuf>,
    /// With `--from-floor`: write `--out` as a compact map (as `koala map compact` would, with
    /// its default index), streamed from the chunks of views so that the map's descriptors are
    /// never all in memory: for maps larger than RAM. The chunks go to `--checkpoints`, else to
    /// a temporary folder beside `--out`.
    #[arg(long, requires = "from_floor", conflicts_with = "shard")]
    pub compact: bool,
    /// With `--from-floor`: views a chunk holds, the unit kept, resumed and divided among
    /// shards (part of the folder's key).
    #[arg(long, requires = "from_floor", default_value_t = koala_scenarios::from_floor::DEFAULT_VIEWS_PER_CHUNK, value_parser = clap::value_parser!(u64).range(1..))]
    pub views_per_chunk: u64,
    /// Detector-descriptor method (see `koala methods`). With `--from-floor`, several
    /// (comma-separated, or `all`) build in one pass, each view rendered once and SEG or SIFT
    /// run once for the methods that share it: `--out` is then a folder holding
    /// `METHOD.koalamap` for each, and `--checkpoints` (or the `--shard` folder) a sub-folder
    /// per method; each map is the same bytes as its build alone.
    #[arg(long, default_value = "seg-sim-3", value_parser = method_list)]
    pub method: MethodList,
    /// Output map file; with `--shard`, the folder of map parts that `koala map merge` joins;
    /// with several `--method`s (and `--from-floor`), the folder of their maps.
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Build only shard I of N: the placed keypoints of the datasets at positions p with
    /// p % N == I, one part file per dataset in `--out` (a finished part is kept when the shard
    /// runs again). `koala map merge` then clusters all parts across shard borders into the
    /// same map as the unsharded command. With `--from-floor`: the chunks of views c with
    /// c % N == I, into the folder `--out`; `koala map --from-floor --checkpoints DIR` then
    /// assembles the map.
    #[arg(long, value_parser = shard)]
    pub shard: Option<Shard>,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Use every n-th mapping frame (≥ 1).
    #[arg(long, default_value_t = 1, value_parser = at_least_one)]
    pub frame_step: usize,
    /// Motion-capture outlier removal on the mapping poses.
    #[arg(long, value_enum, default_value_t = OutliersArg::LocalMotion)]
    pub outliers: OutliersArg,
}

/// `koala map` subcommands.
#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Join every shard's map parts (`koala map --shard I/N --out DIR`) in dataset order and
    /// cluster them into one map: the bytes of the unsharded `koala map`.
    Merge(MergeArgs),
    /// Write the compact form of a map (about 50 bytes a SEG-SIM keypoint, its IVF-SQ8 or
    /// IVF-PQ4 index inside, memory-mapped by `koala localize`): for large maps, to localize
    /// only.
    Compact(CompactArgs),
    /// How two maps' keypoints compare: counts, the keypoints of each with a partner in the
    /// other within a radius, and the partners' position error (a floor map against a
    /// frame-built map of the same floor, for example).
    Compare(CompareArgs),
}

/// `koala map compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The first map (full format): the position errors are its keypoints' distances.
    #[arg(long)]
    pub map: PathBuf,
    /// The map it is compared with (full format).
    #[arg(long)]
    pub with: PathBuf,
    /// Partner radius, millimetres (> 0).
    #[arg(long, default_value_t = 1.0)]
    pub radius_mm: f64,
    /// Compare only the keypoints inside `x_min,y_min,x_max,y_max` (metres).
    #[arg(long, allow_hyphen_values = true, value_parser = region)]
    pub region: Option<Region>,
}

/// `koala map compact`.
#[derive(Debug, Args)]
pub struct CompactArgs {
    /// A full map written by `koala map` or `koala map merge`.
    #[arg(long)]
    pub map: PathBuf,
    /// Output compact map file.
    #[arg(long)]
    pub out: PathBuf,
    /// Lists of the index (default: 2 √n for n keypoints).
    #[arg(long, value_parser = at_least_one)]
    pub nlist: Option<usize>,
    /// Lists probed a query by default (default: max(64, nlist / 48); `koala localize
    /// --index ivf --nlist N --nprobe P` with the stored N overrides it per run).
    #[arg(long, value_parser = at_least_one)]
    pub nprobe: Option<usize>,
    /// Codes of the index: `i8` (IVF-SQ8, the default; about 51 bytes a SIM keypoint at 10⁶)
    /// or `pq4` (4-bit codes scanned by table lookups, re-ranked by the i8 codes: 15 bytes a
    /// SIM keypoint more, a faster scan; docs/compact-maps.md).
    #[arg(long, value_enum)]
    pub codes: Option<CompactCodesArg>,
}

/// `koala map compact --codes`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CompactCodesArg {
    /// i8 codes (IVF-SQ8).
    I8,
    /// 4-bit codes for the scan, i8 codes for the re-ranking (IVF-PQ4 fast scan).
    Pq4,
}

impl From<CompactCodesArg> for koala_localize::geometry::Codes {
    fn from(c: CompactCodesArg) -> Self {
        match c {
            CompactCodesArg::I8 => Self::I8,
            CompactCodesArg::Pq4 => Self::Pq4,
        }
    }
}

/// `koala map merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The folder every shard wrote its parts into.
    #[arg(long)]
    pub parts: PathBuf,
    /// Output map file.
    #[arg(long)]
    pub out: PathBuf,
}

/// `koala localize`.
#[derive(Debug, Args)]
pub struct LocalizeArgs {
    /// A map written by `koala map`.
    #[arg(long)]
    pub map: PathBuf,
    /// Datasets to localize: MCAP files or folders.
    #[arg(long, num_args = 1.., required = true)]
    pub dataset: Vec<PathBuf>,
    /// Output predictions CSV.
    #[arg(long)]
    pub out: PathBuf,
    /// Refuse a map built with another method than this one.
    #[arg(long, value_parser = one_method)]
    pub method: Option<Method>,
    /// Nearest map descriptors per frame keypoint (default: the `[estimate]` of the scenario
    /// the datasets were written from, as `koala run` uses it, else the paper's 20).
    #[arg(long)]
    pub k: Option<usize>,
    #[command(flatten)]
    pub estimate: EstimateArgs,
    #[command(flatten)]
    pub models: ModelArgs,
}

/// Motion-capture outlier removal on the mapping poses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OutliersArg {
    /// The paper's: a frame's position more than 0.8 σ from its 15-frame window's mean is
    /// dropped (it also drops good poses at the track's ends and in U-turns).
    WindowMean,
    /// The default: a motion-capture sample off the local motion of its neighbours (position
    /// or heading) is an outlier, and so is every frame interpolated from one; on the frames'
    /// own poses where a run has no motion-capture stream.
    LocalMotion,
}

impl OutliersArg {
    /// The library's setting.
    pub fn config(self) -> koala_localize::geometry::OutlierConfig {
        match self {
            OutliersArg::WindowMean => koala_localize::geometry::OutlierConfig::paper(),
            OutliersArg::LocalMotion => koala_localize::geometry::OutlierConfig::local_motion(),
        }
    }
}

/// The kNN index over a map's descriptors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum IndexArg {
    /// Exact search up to 10^5 map points, IVF-Flat above (the default).
    Auto,
    /// Always exact search.
    Exact,
    /// Always IVF, with `--nlist` and `--nprobe` (IVF-Flat, or IVF-SQ8 with `--codes i8`).
    Ivf,
}

/// Which candidate matches go to RANSAC.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FilterArg {
    /// The paper's mode filter: the matches around the densest map location.
    Mode,
    /// Pose voting: the matches that vote for the most-voted camera pose (not in the paper).
    Vote,
}

/// Position-estimation options beyond the paper's (which are the defaults).
#[derive(Clone, Debug, Args)]
pub struct EstimateArgs {
    /// The kNN index (default: the scenario's `[estimate] index`, else `auto`).
    #[arg(long, value_enum)]
    pub index: Option<IndexArg>,
    /// IVF lists (k-means centroids), with `--index ivf`.
    #[arg(long, requires = "nprobe")]
    pub nlist: Option<usize>,
    /// IVF lists scanned per query, with `--index ivf` (`= nlist` is exact search).
    #[arg(long, requires = "nlist")]
    pub nprobe: Option<usize>,
    /// IVF row storage, with `--nlist`: `f32` (IVF-Flat, the default) or `i8` (IVF-SQ8: a
    /// quarter of the scan's memory traffic, the candidates re-ranked exactly).
    #[arg(long, value_enum, requires = "nlist")]
    pub codes: Option<CodesArg>,
    /// Refuse a pose whose RANSAC refit has fewer inliers (default: the scenario's, else 0,
    /// the paper's: no such rule). Off-map frames then fail instead of getting a wrong pose.
    #[arg(long)]
    pub min_inliers: Option<usize>,
    /// Which candidate matches go to RANSAC (default: the scenario's `[estimate] filter`, else
    /// `mode`, the paper's).
    #[arg(long, value_enum)]
    pub filter: Option<FilterArg>,
    /// Refit each pose with the robot's velocity over a rolling shutter of this line time,
    /// seconds (default: the scenario's `[estimate] rolling_shutter_line_s`, else 0, the paper's
    /// rigid fit; koala's camera reads a row every 9.45e-6 s). Takes out the yaw the readout's
    /// shear puts into the rigid fit (about 0.6° at 0.3 m/s).
    #[arg(long, value_name = "SECONDS")]
    pub rolling_shutter_line_s: Option<f64>,
}

/// `koala eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Predictions written by `koala localize`.
    #[arg(long)]
    pub predictions: PathBuf,
    /// The datasets the predictions were made on (for the ground truth).
    #[arg(long, num_args = 1.., required = true)]
    pub dataset: Vec<PathBuf>,
    /// Also write the report as JSON here, and as markdown beside it (`.md`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The method the predictions came from, as the report names it (its title, and the
    /// label `koala chart` gives it); free text, not checked against the predictions.
    #[arg(long, default_value = "")]
    pub method: String,
}

/// `koala chart`.
#[derive(Debug, Args)]
pub struct ChartArgs {
    /// Reports, each `[NAME=]FILE`: a `koala eval --out` report, a `koala run` report.json, or
    /// a summary.json of several methods. NAME labels a file's one report (default: its
    /// method, else the file's name without `.json`). Bars and rows keep this order.
    #[arg(required = true, value_name = "[NAME=]FILE")]
    pub reports: Vec<String>,
    /// The SVG chart; the markdown table is written beside it (`.md`).
    #[arg(long)]
    pub out: PathBuf,
    /// The chart's and the table's title (default: the first report's scenario).
    #[arg(long)]
    pub title: Option<String>,
}

/// `koala run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// A built-in scenario name or a path to a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Detector-descriptor method (see `koala methods`); several, comma-separated, or `all`
    /// run in one pass over the frames (SEG runs once per frame for all of them), each with
    /// its own map, predictions and report, plus a `summary.md` table comparing them.
    #[arg(long, default_value = "seg-sim-3", value_parser = method_list)]
    pub method: MethodList,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Output folder for the report (JSON and markdown), the predictions and the map (default
    /// `out/run-SCENARIO-METHOD`; with several methods `out/run-SCENARIO`, one sub-folder per
    /// method).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Read the frames from the datasets `koala synth --scenario SCENARIO --out DIR` wrote,
    /// instead of rendering them in memory (each run's name and seed are checked).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Use every n-th mapping frame (after the scenario's own stride; ≥ 1).
    #[arg(long, default_value_t = 1, value_parser = at_least_one)]
    pub frame_step: usize,
    /// Motion-capture outlier removal on the mapping poses.
    #[arg(long, value_enum, default_value_t = OutliersArg::LocalMotion)]
    pub outliers: OutliersArg,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, value_parser = job_count)]
    pub jobs: Option<usize>,
    /// Nearest map descriptors per frame keypoint, overriding the scenario's `estimate.k`
    /// (the paper's 20).
    #[arg(long)]
    pub k: Option<usize>,
    #[command(flatten)]
    pub estimate: EstimateArgs,
    /// Discard the checkpoints an interrupted run left in `OUT/checkpoints` and start over. By
    /// default the same command goes on where it stopped: every finished mapping and
    /// evaluation run is kept there until the reports are written, and checkpoints from a run
    /// with another scenario, seed, method, model or setting are refused, never reused.
    #[arg(long)]
    pub fresh: bool,
}

/// Dataset container format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// One MCAP file per run (Foxglove protobuf schemas).
    Mcap,
    /// One folder per run: PNG frames, TUM/CSV poses, JSON calibration.
    Folder,
    /// One ROS 2 bag per run: MCAP with CDR messages (sensor_msgs, geometry_msgs, tf2_msgs) that
    /// `ros2 bag play` replays.
    Ros2,
}

/// `koala synth`.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// A built-in scenario name (see `koala scenario list`) or a path to a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Output folder; one dataset per run is written inside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Container format; defaults to the scenario's `dataset.format`.
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Only these runs (comma-separated names, as listed by `koala scenario show`).
    #[arg(long, value_delimiter = ',')]
    pub runs: Vec<String>,
    /// Write only shard I of N (runs are dealt round-robin): `--shard 0/4`. The union of all
    /// shards is byte-identical to an unsharded run.
    #[arg(long, value_parser = shard)]
    pub shard: Option<Shard>,
    /// Worker threads (default: all cores). Output bytes do not depend on it.
    #[arg(long, value_parser = job_count)]
    pub jobs: Option<usize>,
    /// Regenerate runs whose output already exists (by default finished runs are skipped, so
    /// an interrupted `koala synth` resumes where it stopped).
    #[arg(long)]
    pub overwrite: bool,
}

/// `koala render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A built-in scenario name or a path to a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Camera pose on the floor: `x,y,yaw` in metres and degrees (the robot is at rest).
    #[arg(long, allow_hyphen_values = true, value_parser = pose)]
    pub pose: RobotPose,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the class mask (colour-coded) and the granule-id mask next to the frame, as
    /// `NAME.class.png` and `NAME.ids.png`.
    #[arg(long)]
    pub labels: bool,
    /// Render the ideal floor: every camera effect switched off.
    #[arg(long)]
    pub clean: bool,
    /// Draw the floor "weeks later", with the scenario's wear layer (or the default one).
    #[arg(long)]
    pub worn: bool,
    /// Frame index: selects the noise stream.
    #[arg(long, default_value_t = 0)]
    pub frame: u64,
}

/// `koala scenario …`.
#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// List the built-in scenarios.
    List,
    /// Print a scenario fully resolved, every default filled in: ready to copy and edit.
    Show {
        /// A built-in scenario name or a path to a scenario TOML file.
        name: String,
    },
    /// Print a scenario's run names, one a line, in the scenario's order (for scripts and job
    /// schedulers: `deploy/slurm/`).
    Runs {
        /// A built-in scenario name or a path to a scenario TOML file.
        name: String,
        /// Only the mapping or the evaluation runs.
        #[arg(long, value_enum)]
        kind: Option<RunKindArg>,
        /// Print the path of each run's dataset instead: the MCAP file or folder `koala synth
        /// --out DIR` wrote, found in the first of these folders that holds it (repeat for the
        /// folders of `koala synth --shard` runs). A run found in none is an error.
        #[arg(long, value_name = "DIR")]
        data: Vec<PathBuf>,
    },
}

/// A kind of run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RunKindArg {
    /// Runs that build the map.
    Mapping,
    /// Runs that are localized and evaluated.
    Evaluation,
}

/// `koala bench [knn]`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    /// A single benchmark instead of the whole path.
    #[command(subcommand)]
    pub command: Option<BenchCommand>,
    /// The whole path's options.
    #[command(flatten)]
    pub pipeline: BenchPipelineArgs,
}

/// `koala bench`: every stage of the path timed on frames rendered here.
#[derive(Debug, Args)]
pub struct BenchPipelineArgs {
    /// Scenario whose first evaluation run gives the frames (built-in name or TOML path).
    #[arg(long, default_value = "ci-small")]
    pub scenario: String,
    /// Frames rendered and timed.
    #[arg(long, default_value_t = 60, value_parser = at_least_one)]
    pub frames: usize,
    /// Points of the maps the kNN and end-to-end rows query (random unit SIM and SIFT
    /// descriptors, full and compact); 5000000 is the paper's 144 m², the size issue 12's index
    /// and end-to-end targets are set at (about 10 minutes and 9 GB here).
    #[arg(long, default_value_t = 100_000, value_parser = at_least_one)]
    pub map_points: usize,
    /// Threads for map building and `koala synth` (default: all cores); every other stage runs
    /// on one thread.
    #[arg(long, value_parser = job_count)]
    pub jobs: Option<usize>,
    /// Python with `cv2` (opencv-contrib-python-headless) for the OpenCV rows (default:
    /// `$KOALA_PYREF`, else `.venv/bin/python` when it exists).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Skip the OpenCV rows.
    #[arg(long)]
    pub no_opencv: bool,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Output folder for bench.json and bench.md.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
}

/// `koala bench …`.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// kNN indexes (exact, IVF at several nprobe): build time, single-thread latency per query
    /// (median, p95) and recall@k against exact search, on random unit vectors and on real
    /// descriptors (`.npy` files, and SIFT or SIM-3 of a scenario's frames rendered here), with
    /// usearch's HNSW as a peer when its Python package is installed. Writes `bench-knn.json`
    /// and `bench-knn.md` to `--out`.
    Knn(Box<BenchKnnArgs>),
}

/// `--codes`: how an IVF index stores its rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CodesArg {
    /// f32 rows (IVF-Flat).
    F32,
    /// i8 codes (IVF-SQ8), candidates re-ranked exactly.
    I8,
    /// 4-bit codes scanned by table lookups (IVF-PQ4 fast scan), candidates re-ranked exactly.
    Pq4,
}

impl From<CodesArg> for koala_localize::geometry::Codes {
    fn from(c: CodesArg) -> Self {
        match c {
            CodesArg::F32 => Self::F32,
            CodesArg::I8 => Self::I8,
            CodesArg::Pq4 => Self::Pq4,
        }
    }
}

/// `koala bench knn`.
#[derive(Debug, Args)]
pub struct BenchKnnArgs {
    /// Index sizes (rows) of the random unit vectors.
    #[arg(long, value_delimiter = ',', default_value = "100000,1000000")]
    pub sizes: Vec<usize>,
    /// Dimensions of the random unit vectors (30: SIM, 128: SIFT).
    #[arg(long, value_delimiter = ',', default_value = "30,128")]
    pub dims: Vec<usize>,
    /// Skip the random unit vectors (measure real descriptors only).
    #[arg(long)]
    pub no_random: bool,
    /// Queries per data set.
    #[arg(long, default_value_t = 1000)]
    pub queries: usize,
    /// Neighbours per query (recall@k; the paper's k is 20).
    #[arg(long, default_value_t = 20)]
    pub k: usize,
    /// Real descriptors: a `.npy` file of float32 [N, D] (repeatable); `--queries` rows of it
    /// (seeded, at most half) are held out as queries, unless `--query-descriptors` gives them.
    #[arg(long)]
    pub descriptors: Vec<PathBuf>,
    /// The query rows of each `--descriptors` file, in the same order (a `.npy` of float32
    /// [M, D]; the first `--queries` rows are used).
    #[arg(long)]
    pub query_descriptors: Vec<PathBuf>,
    /// Scenario whose SIFT descriptors are measured: all mapping frames as the index, evaluation
    /// frames as queries (built-in name or TOML path).
    #[arg(long, default_value = "ci-small")]
    pub scenario: String,
    /// Skip the `--scenario` SIFT descriptors.
    #[arg(long)]
    pub no_scenario: bool,
    /// Scenarios whose SIM-3 descriptors (seg-sim-3, on the auto ONNX backend) are measured the
    /// same way, e.g. `docs/experiments/knn-sim3/knn-sim3.toml` for real SIM-3 rows at 10⁶
    /// (repeatable).
    #[arg(long)]
    pub sim_scenario: Vec<String>,
    /// Write each scenario set's rows and queries to this folder as NAME-rows.npy and
    /// NAME-queries.npy, to measure again with `--descriptors` and `--query-descriptors`
    /// without rendering.
    #[arg(long)]
    pub save_descriptors: Option<PathBuf>,
    /// Also measure each real set's first N rows (a smaller floor of the same kind), for each N
    /// below its size.
    #[arg(long, value_delimiter = ',')]
    pub real_prefixes: Vec<usize>,
    /// Also measure each real set extended to N rows by a smoothed bootstrap (noisy copies of
    /// its rows at the scale of their nearest-neighbour distance), for each N, e.g. 5000000 for
    /// the 144 m² map size.
    #[arg(long, value_delimiter = ',')]
    pub extend_to: Vec<usize>,
    #[command(flatten)]
    pub models: ModelArgs,
    /// IVF lists (default: what `index = { kind = "auto" }` picks for each size).
    #[arg(long)]
    pub nlist: Option<usize>,
    /// IVF row storage, one index each: `f32` (IVF-Flat), `i8` (IVF-SQ8, re-ranked exactly),
    /// `pq4` (IVF-PQ4 fast scan, re-ranked exactly).
    #[arg(long, value_delimiter = ',', default_value = "f32,i8")]
    pub codes: Vec<CodesArg>,
    /// Candidates re-ranked a query with i8 or pq4 codes, one report row each (default: the
    /// codes' own, `max(4k, 64)` for i8 and `max(4k, 128)` for pq4).
    #[arg(long, value_delimiter = ',')]
    pub candidates: Vec<usize>,
    /// IVF lists probed per query, one report row each (values above nlist become nlist).
    #[arg(long, value_delimiter = ',', default_value = "1,4,8,16,24,32,64,128")]
    pub nprobe: Vec<usize>,
    /// Python with `usearch` for the peer rows, usearch's HNSW in f32 and i8 on the same data
    /// (default: `$KOALA_PYREF`, else `.venv/bin/python` when it exists).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Skip the usearch rows.
    #[arg(long)]
    pub no_peer: bool,
    /// usearch HNSW `expansion_search` values, one row each per dtype.
    #[arg(long, value_delimiter = ',', default_value = "16,32,64,128")]
    pub peer_ef: Vec<usize>,
    /// Output folder for bench-knn.json and bench-knn.md.
    #[arg(long, default_value = "out/bench")]
    pub out: PathBuf,
    /// Seed of the random vectors and of the query samples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads for building, rendering and describing (default: all cores); latency is
    /// always measured on one thread.
    #[arg(long, value_parser = job_count)]
    pub jobs: Option<usize>,
}
