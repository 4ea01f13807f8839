//! reloc from Python: the native module `reloc._reloc`, wrapped by the `reloc` package
//! (`python/reloc`), over the pipeline library (`reloc-pipeline`), never over the CLI.
//!
//! Arrays come in and go out as numpy arrays: images `(H, W, 3)` `uint8` RGB, intrinsics `K`
//! `(3, 3)`, poses `world_from_cam` `(4, 4)` `float64`. Long calls release the GIL. Errors are
//! the `reloc.errors` classes (`RelocError` and its subclasses, a wrong argument a `ValueError`
//! naming it); nothing here panics on user input.

// PyO3's macros expand to the FFI glue, which is unsafe code.
#![allow(unsafe_code)]

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use image::RgbImage;
use numpy::ndarray::{Array2, Array3};
use numpy::prelude::*;
use numpy::{PyArray2, PyArray3, PyReadonlyArray3, PyUntypedArray};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use reloc_data::{Scene, Split};
use reloc_geometry::{PinholeCamera, Pose};
use reloc_pipeline::localizer::{Answer, Localizer as Inner, Query};
use reloc_pipeline::PipelineError;

// ---------------------------------------------------------------------------------------------
// Errors

/// The `reloc.errors` class for a pipeline error: what a caller can act on (a file, the
/// weights, an option).
fn error_class(e: &PipelineError) -> &'static str {
    match e {
        PipelineError::Context { inner, .. } => error_class(inner),
        PipelineError::Data(_)
        | PipelineError::Io { .. }
        | PipelineError::Image { .. }
        | PipelineError::Format { .. }
        | PipelineError::Depth(_)
        | PipelineError::World(_) => "DatasetError",
        PipelineError::Weights(_) | PipelineError::Model(_) | PipelineError::Train(_) => {
            "WeightsError"
        }
        PipelineError::Invalid(_) => "InvalidOptionError",
        _ => "RelocError",
    }
}

/// The Python exception of a pipeline error (a `reloc.errors` class; `RuntimeError` where the
/// module is used without its package).
fn py_err(e: PipelineError) -> PyErr {
    Python::attach(|py| {
        let message = e.to_string();
        match py
            .import("reloc.errors")
            .and_then(|m| m.getattr(error_class(&e)))
            .and_then(|class| class.call1((message.clone(),)))
        {
            Ok(obj) => PyErr::from_value(obj),
            Err(_) => PyRuntimeError::new_err(message),
        }
    })
}

fn value_error(arg: &str, message: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{arg}: {message}"))
}

/// A `ValueError` naming `arg` unless `r` is fine.
fn arg<T, E: std::fmt::Display>(r: Result<T, E>, name: &str) -> PyResult<T> {
    r.map_err(|e| value_error(name, e))
}

// ---------------------------------------------------------------------------------------------
// Progress

/// The pipeline's [`reloc_pipeline::Progress`] calling a Python callable
/// `progress(stage, done, total)` (at most ten times a second per stage, and at its end);
/// messages go to the `reloc` logger. An exception in the callable stops the calls to it and
/// is raised when the work returns.
struct PyProgress {
    callback: Option<Py<PyAny>>,
    state: Mutex<ProgressState>,
}

struct ProgressState {
    what: String,
    total: u64,
    done: u64,
    last: Option<Instant>,
    error: Option<PyErr>,
}

impl PyProgress {
    fn new(callback: Option<Py<PyAny>>) -> Self {
        Self {
            callback,
            state: Mutex::new(ProgressState {
                what: String::new(),
                total: 0,
                done: 0,
                last: None,
                error: None,
            }),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, ProgressState> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn report(&self, force: bool) {
        let Some(cb) = &self.callback else { return };
        let (what, done, total) = {
            let mut s = self.lock();
            if s.error.is_some() {
                return;
            }
            if !force && s.last.is_some_and(|t| t.elapsed().as_secs_f64() < 0.1) {
                return;
            }
            s.last = Some(Instant::now());
            (s.what.clone(), s.done, s.total)
        };
        let result = Python::attach(|py| cb.call1(py, (what, done, total)).map(|_| ()));
        if let Err(e) = result {
            self.lock().error = Some(e);
        }
    }

    /// The callable's exception, if it raised one.
    fn take_error(&self) -> PyResult<()> {
        match self.lock().error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

impl reloc_pipeline::Progress for PyProgress {
    fn start(&self, what: &str, total: u64) {
        {
            let mut s = self.lock();
            s.what = what.to_string();
            s.total = total;
            s.done = 0;
            s.last = None;
        }
        self.report(true);
    }
    fn set_total(&self, total: u64) {
        self.lock().total = total;
    }
    fn set(&self, done: u64) {
        self.lock().done = done;
        self.report(false);
    }
    fn inc(&self) {
        self.lock().done += 1;
        self.report(false);
    }
    fn finish(&self) {
        {
            let mut s = self.lock();
            s.done = s.done.max(s.total);
        }
        self.report(true);
    }
    fn message(&self, text: &str) {
        Python::attach(|py| {
            let _ = py
                .import("logging")
                .and_then(|l| l.call_method1("getLogger", ("reloc",)))
                .and_then(|log| log.call_method1("info", (text,)));
        });
    }
}

/// Runs `work` without the GIL, with `progress`'s callable; its exception (if any) first.
fn detached<T: Send>(
    py: Python<'_>,
    progress: Option<Py<PyAny>>,
    work: impl FnOnce(&PyProgress) -> Result<T, PipelineError> + Send,
) -> PyResult<T> {
    let p = PyProgress::new(progress);
    let out = py.detach(|| work(&p));
    p.take_error()?;
    out.map_err(py_err)
}

// ---------------------------------------------------------------------------------------------
// Arrays

/// An `(H, W, 3)` `uint8` C-contiguous numpy array as an image; a `ValueError` naming `name`
/// otherwise.
fn image_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<RgbImage> {
    let py = obj.py();
    let Ok(arr) = obj.cast::<PyUntypedArray>() else {
        let t = obj
            .get_type()
            .name()
            .map_or_else(|_| "?".to_string(), |n| n.to_string());
        return Err(value_error(
            name,
            format!("expected a numpy array of shape (H, W, 3) and dtype uint8, not {t}"),
        ));
    };
    let dtype = arr.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<u8>(py)) {
        return Err(value_error(
            name,
            format!(
                "dtype {dtype}, expected uint8 RGB (0-255; a float image in [0, 1]: (image * 255).round().astype(np.uint8))"
            ),
        ));
    }
    let shape = arr.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(value_error(
            name,
            format!("shape {shape:?}, expected (H, W, 3) RGB"),
        ));
    }
    if shape[0] < 8 || shape[1] < 8 {
        return Err(value_error(
            name,
            format!(
                "{}x{} pixels: too small to localise (at least 8x8)",
                shape[1], shape[0]
            ),
        ));
    }
    if !arr.is_c_contiguous() {
        return Err(value_error(
            name,
            "the array is not C-contiguous (a slice or a flip): pass np.ascontiguousarray(image)",
        ));
    }
    let ro: PyReadonlyArray3<'_, u8> = obj.extract()?;
    let data = arg(ro.as_slice(), name)?.to_vec();
    let (w, h) = (
        arg(u32::try_from(shape[1]), name)?,
        arg(u32::try_from(shape[0]), name)?,
    );
    RgbImage::from_raw(w, h, data).ok_or_else(|| value_error(name, "the array's size"))
}

/// A 3x3 intrinsic matrix (numpy array or nested sequence) as the camera of a `width x
/// height` image.
fn camera_arg(
    obj: &Bound<'_, PyAny>,
    name: &str,
    width: u32,
    height: u32,
) -> PyResult<PinholeCamera> {
    let rows: Vec<Vec<f64>> = obj.extract().map_err(|_| {
        value_error(
            name,
            "expected a 3x3 intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]",
        )
    })?;
    let cols: Vec<usize> = rows.iter().map(Vec::len).collect();
    if rows.len() != 3 || cols.iter().any(|&c| c != 3) {
        return Err(value_error(
            name,
            format!(
                "a {}x{} matrix, expected 3x3 [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]",
                rows.len(),
                cols.first().copied().unwrap_or(0)
            ),
        ));
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(value_error(name, "holds a value that is not finite"));
    }
    if rows[0][1] != 0.0 || rows[1][0] != 0.0 || rows[2] != [0.0, 0.0, 1.0] {
        return Err(value_error(
            name,
            format!(
                "{rows:?} is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew, last row 0 0 1)"
            ),
        ));
    }
    arg(
        PinholeCamera::new(
            width, height, rows[0][0], rows[1][1], rows[0][2], rows[1][2],
        ),
        name,
    )
}

fn matrix4<'py>(py: Python<'py>, m: &nalgebra::Matrix4<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((4, 4), |(r, c)| m[(r, c)]).into_pyarray(py)
}

/// A 4x4 `world_from_cam` (numpy array or nested sequence) as a pose.
fn pose_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Pose> {
    let rows: Vec<Vec<f64>> = obj
        .extract()
        .map_err(|_| value_error(name, "expected a 4x4 world_from_cam matrix"))?;
    if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
        return Err(value_error(name, "expected a 4x4 world_from_cam matrix"));
    }
    let m = nalgebra::Matrix4::from_fn(|r, c| rows[r][c]);
    let (pose, _) = arg(Pose::from_world_from_cam_matrix(&m), name)?;
    Ok(pose)
}

// ---------------------------------------------------------------------------------------------
// Datasets

/// A dataset in any layout reloc reads (reloc, Cambridge, 7-Scenes, COLMAP, NVM, kapture), as
/// `reloc.open_dataset` opened it: frame names, poses, intrinsics and splits as arrays; images
/// and depth read on demand.
#[pyclass(module = "reloc._reloc", frozen)]
pub struct Dataset {
    scene: Scene,
    path: PathBuf,
}

#[pymethods]
impl Dataset {
    /// The folder it was opened from.
    #[getter]
    fn root(&self) -> String {
        self.path.display().to_string()
    }
    /// The scene's name.
    #[getter]
    fn name(&self) -> String {
        self.scene.name.clone()
    }
    /// The frames' image names, as the dataset writes them (the keys of predictions).
    #[getter]
    fn names(&self) -> Vec<String> {
        self.scene.frames.iter().map(|f| f.name.clone()).collect()
    }
    /// Each frame's image file.
    #[getter]
    fn image_paths(&self) -> Vec<String> {
        self.scene
            .frames
            .iter()
            .map(|f| f.image_path.display().to_string())
            .collect()
    }
    /// `(N, 4, 4)` `float64`: each frame's `world_from_cam` (camera x right, y down, z forward).
    #[getter]
    fn poses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let f = &self.scene.frames;
        let m: Vec<nalgebra::Matrix4<f64>> =
            f.iter().map(|f| f.pose.world_from_cam_matrix()).collect();
        Array3::from_shape_fn((f.len(), 4, 4), |(i, r, c)| m[i][(r, c)]).into_pyarray(py)
    }
    /// `(N, 3, 3)` `float64`: each frame's intrinsic matrix K at the size in `sizes`.
    #[getter]
    fn intrinsics<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let f = &self.scene.frames;
        Array3::from_shape_fn((f.len(), 3, 3), |(i, r, c)| {
            let k = &f[i].camera;
            [[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]][r][c]
        })
        .into_pyarray(py)
    }
    /// `(N, 2)` `int64`: each frame's image width and height (the size K belongs to).
    #[getter]
    fn sizes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let f = &self.scene.frames;
        Array2::from_shape_fn((f.len(), 2), |(i, c)| {
            i64::from(if c == 0 {
                f[i].camera.width
            } else {
                f[i].camera.height
            })
        })
        .into_pyarray(py)
    }
    /// Each frame's split: `"train"` (the map) or `"test"` (the queries).
    #[getter]
    fn split(&self) -> Vec<&'static str> {
        self.scene.frames.iter().map(|f| f.split.as_str()).collect()
    }
    /// The indices of the frames of `split` (`"train"` or `"test"`).
    fn indices(&self, split: &str) -> PyResult<Vec<usize>> {
        let s = split_arg(split)?;
        Ok(self
            .scene
            .frames
            .iter()
            .enumerate()
            .filter(|(_, f)| f.split == s)
            .map(|(i, _)| i)
            .collect())
    }
    /// Frame `index`'s image (an index or a name): `(H, W, 3)` `uint8` RGB as stored.
    fn image<'py>(
        &self,
        py: Python<'py>,
        index: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let i = self.frame_index(index)?;
        let path = self.scene.frames[i].image_path.clone();
        let img = py
            .detach(|| reloc_data::load_rgb(&path))
            .map_err(|e| py_err(e.into()))?;
        let (w, h) = img.dimensions();
        let a = Array3::from_shape_vec((h as usize, w as usize, 3), img.into_raw())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(a.into_pyarray(py))
    }
    /// Frame `index`'s metric depth `(H, W)` `float32` in metres (0 where unknown), or `None`
    /// when the dataset has none for it.
    fn depth<'py>(
        &self,
        py: Python<'py>,
        index: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyArray2<f32>>>> {
        let i = self.frame_index(index)?;
        let frame = &self.scene.frames[i];
        if frame.depth.is_none() {
            return Ok(None);
        }
        let d = py
            .detach(|| reloc_data::load_frame_depth(frame))
            .map_err(|e| py_err(e.into()))?;
        let a = Array2::from_shape_vec((d.height as usize, d.width as usize), d.depth_m)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(Some(a.into_pyarray(py)))
    }
    /// The view of this dataset whose frames `train` / `test` (indices in its frame order, as
    /// `"0-599"` or `"0-99,200-299"`) are the map / the queries; other frames are left out
    /// (`reloc split`'s rule, no files written).
    fn with_split(&self, train: &str, test: &str) -> PyResult<Dataset> {
        let t: reloc_pipeline::split::FrameRanges = arg(train.parse(), "train")?;
        let q: reloc_pipeline::split::FrameRanges = arg(test.parse(), "test")?;
        let scene = reloc_pipeline::split::split_view(&self.scene, &t, &q).map_err(py_err)?;
        Ok(Dataset {
            scene,
            path: self.path.clone(),
        })
    }
    /// What the reader repaired or skipped, each naming the file and line.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.scene.report.warnings.clone()
    }
    fn __len__(&self) -> usize {
        self.scene.frames.len()
    }
    fn __repr__(&self) -> String {
        format!(
            "Dataset({:?}, {} frames: {} train, {} test)",
            self.path.display().to_string(),
            self.scene.frames.len(),
            self.scene.count(Split::Train),
            self.scene.count(Split::Test)
        )
    }
}

impl Dataset {
    fn frame_index(&self, index: &Bound<'_, PyAny>) -> PyResult<usize> {
        if let Ok(i) = index.extract::<i64>() {
            let n = self.scene.frames.len() as i64;
            let j = if i < 0 { i + n } else { i };
            if j < 0 || j >= n {
                return Err(PyIndexError::new_err(format!(
                    "index: frame {i} of a dataset of {n} frames"
                )));
            }
            return Ok(j as usize);
        }
        let name: String = index
            .extract()
            .map_err(|_| value_error("index", "a frame index (int) or an image name (str)"))?;
        self.scene
            .frames
            .iter()
            .position(|f| f.name == name)
            .ok_or_else(|| value_error("index", format!("no frame named {name:?}")))
    }
}

fn split_arg(s: &str) -> PyResult<Split> {
    match s {
        "train" => Ok(Split::Train),
        "test" => Ok(Split::Test),
        other => Err(value_error(
            "split",
            format!("{other:?}: expected \"train\" or \"test\""),
        )),
    }
}

/// Opens a dataset folder (the layout is detected). `seven_scenes`: `"file"` (the dataset's
/// intrinsics file, else f = 585, raw depth) or `"kinect"` (colour f = 525, depth registered to
/// colour). `poses`: a pose file (`name qw qx qy qz tx ty tz`, `cam_from_world`, as hloc writes
/// them) replacing the dataset's poses, matched by name. `skip_bad`: leave out the entries that
/// cannot be read (listed in `warnings`) instead of raising.
#[pyfunction]
#[pyo3(signature = (path, seven_scenes = "file", poses = None, skip_bad = false))]
fn open_dataset(
    py: Python<'_>,
    path: PathBuf,
    seven_scenes: &str,
    poses: Option<PathBuf>,
    skip_bad: bool,
) -> PyResult<Dataset> {
    let reading = match seven_scenes {
        "file" => reloc_pipeline::options::SevenScenesReading::File,
        "kinect" => reloc_pipeline::options::SevenScenesReading::Kinect,
        other => {
            return Err(value_error(
                "seven_scenes",
                format!("{other:?}: expected \"file\" or \"kinect\""),
            ))
        }
    };
    if !path.exists() {
        return Err(py_err(PipelineError::Io {
            path: path.clone(),
            cause: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        }));
    }
    let options = reloc_data::OpenOptions {
        skip_bad,
        ..reading.open_options()
    };
    let scene = py
        .detach(|| -> Result<Scene, PipelineError> {
            let scene = reloc_data::open_with(&path, &options)?;
            match &poses {
                Some(file) => {
                    let mut view = scene.clone();
                    reloc_pipeline::split::poses_from_file(&mut view, &scene, file, skip_bad)?;
                    Ok(view)
                }
                None => Ok(scene),
            }
        })
        .map_err(py_err)?;
    Ok(Dataset { scene, path })
}

/// The dataset `map` names: a `Dataset`, or a path opened with the default reading.
fn scene_of(py: Python<'_>, map: &Bound<'_, PyAny>) -> PyResult<(Scene, PathBuf)> {
    if let Ok(d) = map.cast::<Dataset>() {
        let d = d.get();
        return Ok((d.scene.clone(), d.path.clone()));
    }
    let path: PathBuf = map
        .extract()
        .map_err(|_| value_error("map", "a reloc.Dataset or the path of a dataset folder"))?;
    let d = open_dataset(py, path, "file", None, false)?;
    Ok((d.scene, d.path))
}

// ---------------------------------------------------------------------------------------------
// Localisation

/// One localised query.
#[pyclass(module = "reloc._reloc", name = "Result", frozen)]
pub struct Result_ {
    answer: Answer,
    has_model: bool,
}

#[pymethods]
impl Result_ {
    /// The query's name.
    #[getter]
    fn name(&self) -> String {
        self.answer.localized.name.clone()
    }
    /// `(4, 4)` `float64`: the camera's pose, camera to world.
    #[getter]
    fn world_from_cam<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix4(py, &self.answer.localized.pose.world_from_cam_matrix())
    }
    /// `(4, 4)` `float64`: world to camera (what COLMAP and pycolmap call `cam_from_world`).
    #[getter]
    fn cam_from_world<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix4(py, &self.answer.localized.pose.cam_from_world_matrix())
    }
    /// `cam_from_world` as `(qw, qx, qy, qz, tx, ty, tz)`, the hloc / COLMAP convention.
    #[getter]
    fn qvec_tvec(&self) -> [f64; 7] {
        let (q, t) = self.answer.localized.pose.cam_from_world();
        let [w, x, y, z] = reloc_geometry::quaternion_to_wxyz(&q);
        [w, x, y, z, t.x, t.y, t.z]
    }
    /// The camera centre in world coordinates (metres).
    #[getter]
    fn centre(&self) -> [f64; 3] {
        let c = self.answer.localized.pose.centre_world;
        [c.x, c.y, c.z]
    }
    /// The nearest map image (the pose the answer starts from).
    #[getter]
    fn nn(&self) -> String {
        self.answer.localized.nn.clone()
    }
    /// The retrieved map images, best first.
    #[getter]
    fn neighbours(&self) -> Vec<String> {
        self.answer.neighbours.clone()
    }
    /// `"refined"` (PnP on matches), `"regressed"` (the model's relative pose on the NN's),
    /// or `"retrieval"` (the NN's pose).
    #[getter]
    fn status(&self) -> &'static str {
        self.answer.status(self.has_model).as_str()
    }
    /// Why the refinement fell back (`None`: refined, or no refinement asked for).
    #[getter]
    fn reason(&self) -> Option<String> {
        self.answer.fallback_reason().map(str::to_string)
    }
    /// Whether the refinement ran and succeeded (`None`: no refinement asked for).
    #[getter]
    fn refined(&self) -> Option<bool> {
        self.answer.localized.refine.as_ref().map(|r| r.refined)
    }
    /// 2D-3D matches and PnP inliers of the refinement (`None` without refinement).
    #[getter]
    fn matches(&self) -> Option<usize> {
        self.answer.localized.refine.as_ref().map(|r| r.matches)
    }
    #[getter]
    fn inliers(&self) -> Option<usize> {
        self.answer.localized.refine.as_ref().map(|r| r.inliers)
    }
    /// Where the time went, in milliseconds: `retrieval`, `regression`, `refinement`.
    #[getter]
    fn timing_ms<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.answer.timing;
        let d = PyDict::new(py);
        d.set_item("retrieval", t.retrieval_secs * 1e3)?;
        d.set_item("regression", t.regression_secs * 1e3)?;
        d.set_item("refinement", t.refine_secs * 1e3)?;
        Ok(d)
    }
    /// The answer as reloc's JSON predictions entry (what `reloc eval` reads).
    fn to_json(&self) -> String {
        reloc_pipeline::answer::predictions_json(std::slice::from_ref(&self.answer.localized))
    }
    fn __repr__(&self) -> String {
        let c = self.answer.localized.pose.centre_world;
        format!(
            "Result({:?}, status={:?}, nn={:?}, centre=[{:.3}, {:.3}, {:.3}])",
            self.answer.localized.name,
            self.status(),
            self.answer.localized.nn,
            c.x,
            c.y,
            c.z
        )
    }
}

/// Localizer(map, *, retrieval=None, model=None, refine=None, features=None, depth=None,
///           points=None, top_k=1, refine_top_k=None, take="both", scene=None, ...)
///
/// A map ready for queries: built once (the map images at the working size, the retrieval
/// index, the trained model, the refinement's map features as they are needed), then
/// `localize(image, K)` as often as needed, from any number of threads (the GIL is released).
///
/// map: a `reloc.Dataset` or a dataset folder; its training split is the map.
/// retrieval: "imagenet" (GeM on torchvision's ImageNet MobileNetV2, found as `reloc weights`
///     finds it or given with `imagenet_weights`), "gem" (GeM on `model`'s backbone, the
///     paper's), "histogram" or "thumbnail" (weight-free); default: "gem" with a model, else
///     "imagenet" where its weights are found, else "histogram".
/// model: a `reloc train` output folder: the relative pose regressor (paper Sec. 3.3);
///     without one the answer is the nearest map image's pose (refined if asked).
/// refine: "pnp" (or True): match local features of the query and its retrieved map images,
///     lift the map's with its metric depth, PnP + RANSAC + Levenberg-Marquardt; the status
///     says whether it refined or fell back, and why.
/// features: "sift", "orb", "xfeat", "xfeat-lighterglue" (default: the scene preset's).
/// depth: a `reloc depth` folder of fused map depth (default: the dataset's own depth, else a
///     `depth/` folder beside it). points: "nvm:FILE", "colmap:DIR" or "kapture:DIR": the map's
///     3-D from an SfM model instead.
/// top_k: map images the regression fuses; refine_top_k: map images the refinement matches.
/// take: "both" (the paper) or "rotation" (the model's rotation with the NN's centre).
/// scene: "indoor" or "outdoor" refinement preset (default: detected from the poses).
/// short_side: the working short side without a model (with one, the model's input size).
/// seed: the RANSAC seed. device: "cpu" (and "wgpu"/"cuda" in builds with those backends).
/// progress: a callable `f(stage, done, total)`, e.g. `reloc.tqdm_progress()`.
///
/// `localize(image, K, name=None)` -> `reloc.Result` (`world_from_cam`, `nn`, `status`, ...);
/// `localize_many(images, Ks, names=None, progress=None)` -> list of them. A query's answer
/// does not depend on the queries beside it.
#[pyclass(module = "reloc._reloc", frozen)]
pub struct Localizer {
    /// Boxed: the localizer holds 64-byte-aligned buffers (burn's), and a Python object's
    /// storage is only 16-byte aligned.
    inner: Box<Inner>,
    has_model: bool,
}

#[pymethods]
impl Localizer {
    /// See `help(reloc.Localizer)`.
    #[new]
    #[pyo3(signature = (
        map, *, retrieval = None, model = None, refine = None, features = None, depth = None,
        points = None, top_k = 1, refine_top_k = None, take = "both", scene = None,
        imagenet_weights = None, gem_weights = None, gem_depth = 50, short_side = 90,
        gem_scale = 2.0, refine_config = None, refine_weights = None, seed = 0, device = "cpu",
        progress = None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        map: &Bound<'_, PyAny>,
        retrieval: Option<&str>,
        model: Option<PathBuf>,
        refine: Option<&Bound<'_, PyAny>>,
        features: Option<String>,
        depth: Option<PathBuf>,
        points: Option<String>,
        top_k: usize,
        refine_top_k: Option<usize>,
        take: &str,
        scene: Option<&str>,
        imagenet_weights: Option<PathBuf>,
        gem_weights: Option<PathBuf>,
        gem_depth: u32,
        short_side: u32,
        gem_scale: f64,
        refine_config: Option<PathBuf>,
        refine_weights: Option<PathBuf>,
        seed: u64,
        device: &str,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<Self> {
        use reloc_pipeline::options::Retrieval;
        let (scene_data, root) = scene_of(py, map)?;
        let retrieval = match retrieval {
            None => {
                reloc_pipeline::localize::default_retrieval(
                    model.is_some(),
                    false,
                    imagenet_weights.as_deref(),
                )
                .0
            }
            Some("imagenet") => Retrieval::Imagenet,
            Some("gem") => Retrieval::Gem,
            Some("histogram") => Retrieval::Histogram,
            Some("thumbnail") => Retrieval::Thumbnail,
            Some(other) => {
                return Err(value_error(
                    "retrieval",
                    format!("{other:?}: expected \"imagenet\", \"gem\" (a model's backbone), \"histogram\" or \"thumbnail\""),
                ))
            }
        };
        let take = match take {
            "both" => reloc_train::Take::Both,
            "rotation" => reloc_train::Take::Rotation,
            other => {
                return Err(value_error(
                    "take",
                    format!("{other:?}: expected \"both\" or \"rotation\""),
                ))
            }
        };
        let scene_preset = scene_preset_arg(scene)?;
        let refine = match refine {
            None => false,
            Some(v) => {
                if let Ok(b) = v.extract::<bool>() {
                    b
                } else {
                    match v.extract::<String>().as_deref() {
                        Ok("pnp") => true,
                        _ => {
                            return Err(value_error(
                                "refine",
                                "expected None, False, True or \"pnp\"",
                            ))
                        }
                    }
                }
            }
        };
        if top_k == 0 {
            return Err(value_error("top_k", "must be at least 1"));
        }
        let points = match points {
            Some(p) => Some(arg(
                p.parse::<reloc_pipeline::options::SparseSource>(),
                "points",
            )?),
            None => None,
        };
        let device = reloc_train::select_device(device).map_err(|e| value_error("device", e))?;
        let request = refine.then_some(reloc_pipeline::refine::RefineRequest {
            preset: scene_preset,
            config_file: refine_config,
            features,
            top_k: refine_top_k,
            seed,
            depth,
            points,
            weights: refine_weights,
        });
        let has_model = model.is_some();
        let inner = detached(py, progress, move |p| {
            let refine = match request {
                Some(r) => Some(reloc_pipeline::refine::resolve_features(
                    r.options(&scene_data, &root)?,
                    p,
                )),
                None => None,
            };
            let options = reloc_pipeline::localize::LocalizeOptions {
                model,
                short_side,
                retrieval,
                take,
                gem_scale,
                imagenet_weights,
                gem_weights,
                gem_depth,
                top_k,
                seed,
                refine,
                ..Default::default()
            };
            Inner::new(scene_data, options, &device, p).map(Box::new)
        })?;
        Ok(Self { inner, has_model })
    }

    /// Localises one image: `image` `(H, W, 3)` `uint8` RGB, `K` its `3x3` intrinsics.
    #[pyo3(signature = (image, K, name = None))]
    #[allow(non_snake_case)]
    fn localize(
        &self,
        py: Python<'_>,
        image: &Bound<'_, PyAny>,
        K: &Bound<'_, PyAny>,
        name: Option<String>,
    ) -> PyResult<Result_> {
        let rgb = image_arg(image, "image")?;
        let camera = camera_arg(K, "K", rgb.width(), rgb.height())?;
        let query = Query {
            name: name.unwrap_or_else(|| "query".into()),
            rgb,
            camera,
        };
        let answer = detached(py, None, |_| self.inner.localize(&query))?;
        Ok(Result_ {
            answer,
            has_model: self.has_model,
        })
    }

    /// Localises several images (a list of arrays) with their intrinsics (one `K` for all, or
    /// one per image); `names` default to `"0"`, `"1"`, ...
    #[pyo3(signature = (images, Ks, names = None, progress = None))]
    #[allow(non_snake_case)]
    fn localize_many(
        &self,
        py: Python<'_>,
        images: &Bound<'_, PyAny>,
        Ks: &Bound<'_, PyAny>,
        names: Option<Vec<String>>,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<Vec<Result_>> {
        let images: Vec<Bound<'_, PyAny>> = images
            .try_iter()
            .map_err(|_| value_error("images", "a list of (H, W, 3) uint8 arrays"))?
            .collect::<PyResult<_>>()?;
        let one_k = Ks
            .extract::<Vec<Vec<f64>>>()
            .is_ok_and(|r| r.len() == 3 && r.iter().all(|c| c.len() == 3));
        let ks: Vec<Bound<'_, PyAny>> = if one_k {
            vec![Ks.clone(); images.len()]
        } else {
            Ks.try_iter()
                .map_err(|_| value_error("Ks", "one 3x3 K, or a list of one per image"))?
                .collect::<PyResult<_>>()?
        };
        if ks.len() != images.len() {
            return Err(value_error(
                "Ks",
                format!(
                    "{} intrinsic matrices for {} images",
                    ks.len(),
                    images.len()
                ),
            ));
        }
        if let Some(n) = &names {
            if n.len() != images.len() {
                return Err(value_error(
                    "names",
                    format!("{} names for {} images", n.len(), images.len()),
                ));
            }
        }
        let mut queries = Vec::with_capacity(images.len());
        for (i, (img, k)) in images.iter().zip(&ks).enumerate() {
            let rgb = image_arg(img, &format!("images[{i}]"))?;
            let camera = camera_arg(k, &format!("Ks[{i}]"), rgb.width(), rgb.height())?;
            let name = names
                .as_ref()
                .map_or_else(|| i.to_string(), |n| n[i].clone());
            queries.push(Query { name, rgb, camera });
        }
        let (answers, _) = detached(py, progress, |p| {
            self.inner.localize_many(&queries, None, p)
        })?;
        Ok(answers
            .into_iter()
            .map(|answer| Result_ {
                answer,
                has_model: self.has_model,
            })
            .collect())
    }

    /// The map images' names (the training split), in order.
    #[getter]
    fn map_names(&self) -> Vec<String> {
        self.inner
            .map_names()
            .into_iter()
            .map(str::to_string)
            .collect()
    }

    /// The options in use, as JSON (the refinement's features fallback resolved).
    fn options_json(&self) -> PyResult<String> {
        let o = self.inner.options();
        let refine = match &o.refine {
            Some(r) => {
                serde_json::to_value(r).map_err(|e| PyRuntimeError::new_err(e.to_string()))?
            }
            None => serde_json::Value::Null,
        };
        let v = serde_json::json!({
            "model": o.model,
            "retrieval": format!("{:?}", o.retrieval).to_lowercase(),
            "top_k": o.top_k,
            "short_side": self.inner.short_side(),
            "refine": refine,
        });
        Ok(v.to_string())
    }

    fn __repr__(&self) -> String {
        format!(
            "Localizer({:?}, {} map images)",
            self.inner.scene().root.display().to_string(),
            self.inner.map_names().len()
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Poses and evaluation

fn format_arg(format: Option<&str>, name: &str) -> PyResult<Option<reloc_eval::PoseFormat>> {
    use reloc_eval::PoseFormat;
    match format {
        None => Ok(None),
        Some(f) => PoseFormat::ALL
            .into_iter()
            .find(|p| p.as_str() == f)
            .map(Some)
            .ok_or_else(|| {
                value_error(
                    name,
                    format!(
                        "{f:?}: one of {}",
                        PoseFormat::ALL.map(|p| p.as_str()).join(", ")
                    ),
                )
            }),
    }
}

/// A pose file or dataset folder as `{name: world_from_cam (4, 4)}`.
#[pyfunction]
#[pyo3(signature = (path, format = None, split = None))]
fn read_poses<'py>(
    py: Python<'py>,
    path: PathBuf,
    format: Option<&str>,
    split: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let format = format_arg(format, "format")?;
    let split = split.map(split_arg).transpose()?;
    let set = py
        .detach(|| reloc_eval::read::read_poses(&path, format, split))
        .map_err(|e| py_err(e.into()))?;
    let d = PyDict::new(py);
    for e in &set.entries {
        d.set_item(&e.name, matrix4(py, &e.pose.world_from_cam_matrix()))?;
    }
    Ok(d)
}

/// Entries from `{name: world_from_cam}` or a list of `Result`s.
fn entries_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<reloc_eval::PoseEntry>> {
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut out = Vec::with_capacity(d.len());
        for (k, v) in d.iter() {
            let key: String = k
                .extract()
                .map_err(|_| value_error(name, "keys must be image names (str)"))?;
            let pose = pose_arg(&v, &format!("{name}[{key:?}]"))?;
            out.push(reloc_eval::PoseEntry::new(key, pose));
        }
        return Ok(out);
    }
    if let Ok(list) = obj.cast::<PyList>() {
        let mut out = Vec::with_capacity(list.len());
        for (i, item) in list.iter().enumerate() {
            let r = item
                .cast::<Result_>()
                .map_err(|_| value_error(&format!("{name}[{i}]"), "expected a reloc Result"))?;
            out.extend(reloc_pipeline::answer::pose_entries(std::slice::from_ref(
                &r.get().answer.localized,
            )));
        }
        return Ok(out);
    }
    Err(value_error(
        name,
        "a path, a {name: world_from_cam} dict or a list of Results",
    ))
}

/// Writes poses (`{name: world_from_cam}` or a list of `Result`s) as `"reloc"` JSON, `"hloc"`
/// or `"cambridge"`.
#[pyfunction]
#[pyo3(signature = (path, poses, format = "reloc"))]
fn write_poses(path: PathBuf, poses: &Bound<'_, PyAny>, format: &str) -> PyResult<()> {
    let f = match format {
        "reloc" => reloc_eval::PoseFormat::RelocJson,
        other => format_arg(Some(other), "format")?.unwrap_or(reloc_eval::PoseFormat::RelocJson),
    };
    let entries = entries_arg(poses, "poses")?;
    reloc_eval::read::write_poses(&path, f, &entries).map_err(|e| py_err(e.into()))
}

/// Evaluation as `reloc eval` does it; returns its `results.json` as text.
/// `predictions`: `[(method, path or poses)]`; `ground_truth`: a path.
#[pyfunction]
#[pyo3(signature = (predictions, ground_truth, split = Some("test"), thresholds = None, scene = None))]
fn evaluate_json(
    py: Python<'_>,
    predictions: Vec<(String, Bound<'_, PyAny>)>,
    ground_truth: &Bound<'_, PyAny>,
    split: Option<&str>,
    thresholds: Option<Vec<(f64, f64)>>,
    scene: Option<String>,
) -> PyResult<String> {
    let options = reloc_pipeline::evaluate::EvalOptions {
        split: split.map(split_arg).transpose()?,
        thresholds: thresholds.unwrap_or_else(|| reloc_eval::DEFAULT_THRESHOLDS.to_vec()),
        scene,
        ..Default::default()
    };
    // In-memory poses go through a file in reloc's JSON format, read back by the same reader
    // as `reloc eval`'s: the two agree by construction.
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let dir = std::env::temp_dir().join(format!(
        "reloc-py-eval-{}-{}",
        std::process::id(),
        CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    let ground_truth = match ground_truth.extract::<PathBuf>() {
        Ok(p) => p,
        Err(_) => {
            let entries = entries_arg(ground_truth, "ground_truth")?;
            let path = dir.join("ground_truth.json");
            reloc_eval::read::write_poses(&path, reloc_eval::PoseFormat::RelocJson, &entries)
                .map_err(|e| py_err(e.into()))?;
            path
        }
    };
    let mut files = Vec::new();
    for (i, (method, p)) in predictions.iter().enumerate() {
        if let Ok(path) = p.extract::<PathBuf>() {
            files.push((method.clone(), path));
            continue;
        }
        let entries = entries_arg(p, &format!("predictions[{method:?}]"))?;
        let path = dir.join(format!("{i}.json"));
        reloc_eval::read::write_poses(&path, reloc_eval::PoseFormat::RelocJson, &entries)
            .map_err(|e| py_err(e.into()))?;
        files.push((method.clone(), path));
    }
    let report =
        py.detach(|| reloc_pipeline::evaluate::evaluate_files(&files, &ground_truth, &options));
    let _ = std::fs::remove_dir_all(&dir);
    let report = report.map_err(py_err)?;
    serde_json::to_string(&report).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

// ---------------------------------------------------------------------------------------------
// Stages

/// Localises the test split of a dataset against its training split as `reloc localize`
/// does, writing its files into `out`; returns `{name: world_from_cam}`.
#[pyfunction]
#[pyo3(signature = (dataset, out, retrieval = "histogram", short_side = 90, refine = false, progress = None))]
fn localize_split<'py>(
    py: Python<'py>,
    dataset: &Bound<'py, PyAny>,
    out: PathBuf,
    retrieval: &str,
    short_side: u32,
    refine: bool,
    progress: Option<Py<PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    use reloc_pipeline::options::Retrieval;
    let (scene, root) = scene_of(py, dataset)?;
    let retrieval = match retrieval {
        "imagenet" => Retrieval::Imagenet,
        "histogram" => Retrieval::Histogram,
        "thumbnail" => Retrieval::Thumbnail,
        other => return Err(value_error("retrieval", format!("{other:?}"))),
    };
    let loc = detached(py, progress, move |p| {
        let refine = if refine {
            Some(reloc_pipeline::refine::resolve_features(
                reloc_pipeline::refine::RefineRequest::default().options(&scene, &root)?,
                p,
            ))
        } else {
            None
        };
        let options = reloc_pipeline::localize::LocalizeOptions {
            short_side,
            retrieval,
            refine,
            ..Default::default()
        };
        let (loc, _) = reloc_pipeline::localize::run(
            &scene,
            &options,
            &out,
            &burn::tensor::Device::flex(),
            p,
        )?;
        Ok(loc)
    })?;
    let d = PyDict::new(py);
    for l in &loc {
        d.set_item(&l.name, matrix4(py, &l.pose.world_from_cam_matrix()))?;
    }
    Ok(d)
}

/// Renders a built-in world (`"street"` or `"room"`) into `out` as a dataset; returns the
/// generation summary as JSON.
#[pyfunction]
#[pyo3(signature = (out, world = "street", seed = 0, size = None, frames = None, progress = None))]
fn generate_world(
    py: Python<'_>,
    out: PathBuf,
    world: &str,
    seed: u64,
    size: Option<(u32, u32)>,
    frames: Option<(usize, usize)>,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let preset = world_arg(world)?;
    let options = reloc_pipeline::world::WorldOptions {
        preset,
        seed,
        size,
        frames,
        format: reloc_world::OutputFormat::Reloc,
        overwrite: true,
    };
    let summary = detached(py, progress, |p| {
        reloc_pipeline::world::generate(&options, &out, p)
    })?;
    serde_json::to_string(&summary).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

fn world_arg(world: &str) -> PyResult<reloc_pipeline::options::WorldPreset> {
    use reloc_pipeline::options::WorldPreset;
    match world {
        "street" => Ok(WorldPreset::Street),
        "room" => Ok(WorldPreset::Room),
        other => Err(value_error(
            "world",
            format!("{other:?}: expected \"street\" or \"room\""),
        )),
    }
}

/// The pose-bias analysis (paper Sec. 3.1) of a dataset, its figures written into `out`;
/// returns `analysis.json`'s text.
#[pyfunction]
#[pyo3(signature = (dataset, out, yaw_radius_deg = 5.0, radius_m = None, progress = None))]
fn analyze(
    py: Python<'_>,
    dataset: &Bound<'_, PyAny>,
    out: PathBuf,
    yaw_radius_deg: f64,
    radius_m: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let (scene, _) = scene_of(py, dataset)?;
    let analysis = detached(py, progress, |_| {
        let (a, angles) = reloc_pipeline::analyze::analyze_scene(&scene, yaw_radius_deg, radius_m)?;
        reloc_pipeline::analyze::write(&out, &a, &angles)?;
        Ok(a)
    })?;
    serde_json::to_string(&analysis).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The whole method on a built-in world, with its report (`reloc demo`); returns the path of
/// `report.md`.
#[pyfunction]
#[pyo3(signature = (out, world = "street", quick = true, seed = 0, imagenet_weights = None, progress = None))]
fn demo(
    py: Python<'_>,
    out: PathBuf,
    world: &str,
    quick: bool,
    seed: u64,
    imagenet_weights: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let options = reloc_pipeline::demo::DemoOptions {
        preset: world_arg(world)?,
        quick,
        paper: false,
        seed,
        mlp: false,
        imagenet_weights,
        xfeat_weights: reloc_pipeline::demo::xfeat_weights_found(),
    };
    let report = detached(py, progress, |p| {
        reloc_pipeline::demo::run(&options, &out, &burn::tensor::Device::flex(), p)
    })?;
    Ok(report.display().to_string())
}

/// The fused depth of the paper's Sec. 3.2 (`reloc depth`): sparse metric depth (`"dataset"`:
/// the frames' own, `"simulate"`, `"nvm:FILE"`, `"colmap:DIR"`, `"kapture:DIR"`) aligned with
/// a dense relative prior (`"densify"`, `"simulate"`, `"files:DIR"`, `"onnx:MODEL"` in builds
/// with ONNX) by scale and shift, written into `out`; returns the outcome as JSON.
#[pyfunction]
#[pyo3(signature = (dataset, out, sparse = "dataset", dense = "densify", short_side = None, split = "train", seed = 0, progress = None))]
#[allow(clippy::too_many_arguments)]
fn fuse_depth(
    py: Python<'_>,
    dataset: &Bound<'_, PyAny>,
    out: PathBuf,
    sparse: &str,
    dense: &str,
    short_side: Option<u32>,
    split: &str,
    seed: u64,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    use reloc_pipeline::options::FrameSplit;
    let (scene, _) = scene_of(py, dataset)?;
    let split = match split {
        "train" => FrameSplit::Train,
        "test" => FrameSplit::Test,
        "all" => FrameSplit::All,
        other => {
            return Err(value_error(
                "split",
                format!("{other:?}: expected \"train\", \"test\" or \"all\""),
            ))
        }
    };
    let options = reloc_pipeline::depth::DepthOptions {
        sparse: arg(sparse.parse(), "sparse")?,
        dense: arg(dense.parse(), "dense")?,
        short_side,
        split,
        seed,
        skip_bad: false,
    };
    let outcome = detached(py, progress, |p| {
        reloc_pipeline::depth::run(&scene, &options, &out, p)
    })?;
    to_json(&outcome)
}

/// In- or Out-of-Distribution synthetic views (paper Sec. 3.2, `reloc synth`): `mode` `"in"`,
/// `"out"` or `"auto"`, `per_image` views per training image, forward-warped from the fused
/// depth in `depth`; written into `out` as a reloc dataset; returns the outcome as JSON.
#[pyfunction]
#[pyo3(signature = (dataset, depth, out, mode = "out", per_image = 1, scene = None, seed = 0, progress = None))]
#[allow(clippy::too_many_arguments)]
fn synthesize(
    py: Python<'_>,
    dataset: &Bound<'_, PyAny>,
    depth: PathBuf,
    out: PathBuf,
    mode: &str,
    per_image: usize,
    scene: Option<&str>,
    seed: u64,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    use reloc_pipeline::options::ViewMode;
    let (data, _) = scene_of(py, dataset)?;
    let mode = match mode {
        "in" => ViewMode::In,
        "out" => ViewMode::Out,
        "auto" => ViewMode::Auto,
        other => {
            return Err(value_error(
                "mode",
                format!("{other:?}: expected \"in\", \"out\" or \"auto\""),
            ))
        }
    };
    if per_image == 0 {
        return Err(value_error("per_image", "must be at least 1"));
    }
    let options = reloc_pipeline::synth::SynthOptions {
        mode,
        per_image,
        preset: scene_preset_arg(scene)?,
        seed,
        skip_bad: false,
    };
    let outcome = detached(py, progress, |p| {
        reloc_pipeline::synth::write_views(&data, &depth, &options, &out, p)
    })?;
    to_json(&outcome)
}

/// Trains the relative pose regressor (paper Sec. 3.3, `reloc train`) on real and synthetic
/// pairs (`synth`: `"none"`, `"in"`, `"out"`, `"auto"`) from the fused depth in `depth`, with a
/// training preset (`"cpu"`, `"cpu-xfeat"`, `"cpu-tokens"`, `"cpu-scratch"`, `"paper"`, or a TOML file);
/// resumable (`resume=True`); returns the outcome as JSON. The folder is a `model` for
/// `reloc.Localizer`.
#[pyfunction]
#[pyo3(signature = (dataset, depth, out, synth = "out", preset = "cpu", epochs = None, steps = None, backbone_weights = None, scene = None, resume = false, seed = 0, device = "cpu", progress = None))]
#[allow(clippy::too_many_arguments)]
fn train(
    py: Python<'_>,
    dataset: &Bound<'_, PyAny>,
    depth: PathBuf,
    out: PathBuf,
    synth: &str,
    preset: &str,
    epochs: Option<usize>,
    steps: Option<usize>,
    backbone_weights: Option<PathBuf>,
    scene: Option<&str>,
    resume: bool,
    seed: u64,
    device: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let (data, _) = scene_of(py, dataset)?;
    let synth = reloc_train::SynthMode::parse(synth).ok_or_else(|| {
        value_error(
            "synth",
            format!("{synth:?}: expected \"none\", \"in\", \"out\" or \"auto\""),
        )
    })?;
    let device = reloc_train::select_device(device).map_err(|e| value_error("device", e))?;
    let options = reloc_pipeline::train::TrainOptions {
        synth,
        preset: arg(preset.parse(), "preset")?,
        backbone_weights,
        epochs,
        steps,
        scene_preset: scene_preset_arg(scene)?,
        resume,
        seed,
        ..Default::default()
    };
    let outcome = detached(py, progress, |p| {
        reloc_pipeline::train::run(
            &data,
            &depth,
            &options,
            &out,
            &reloc_train::Placement::single(device.clone()),
            p,
        )
    })?;
    to_json(&serde_json::json!({
        "checkpoint": outcome.checkpoint,
        "metrics": outcome.metrics,
        "real_pairs": outcome.real_pairs,
        "features_from_cache": outcome.features_from_cache,
        "warnings": outcome.warnings,
    }))
}

fn scene_preset_arg(scene: Option<&str>) -> PyResult<Option<reloc_synth::ScenePreset>> {
    match scene {
        None => Ok(None),
        Some("indoor") => Ok(Some(reloc_synth::ScenePreset::Indoor)),
        Some("outdoor") => Ok(Some(reloc_synth::ScenePreset::Outdoor)),
        Some(other) => Err(value_error(
            "scene",
            format!("{other:?}: expected \"indoor\" or \"outdoor\""),
        )),
    }
}

fn to_json<T: serde::Serialize>(v: &T) -> PyResult<String> {
    serde_json::to_string(v).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The native module.
#[pymodule]
fn _reloc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Dataset>()?;
    m.add_class::<Localizer>()?;
    m.add_class::<Result_>()?;
    m.add_function(wrap_pyfunction!(open_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(read_poses, m)?)?;
    m.add_function(wrap_pyfunction!(write_poses, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_json, m)?)?;
    m.add_function(wrap_pyfunction!(localize_split, m)?)?;
    m.add_function(wrap_pyfunction!(generate_world, m)?)?;
    m.add_function(wrap_pyfunction!(analyze, m)?)?;
    m.add_function(wrap_pyfunction!(fuse_depth, m)?)?;
    m.add_function(wrap_pyfunction!(synthesize, m)?)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(demo, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
