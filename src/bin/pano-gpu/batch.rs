//! Runs over many panoramas: inputs from files, folders and glob patterns, outputs
//! named after each input in `--out-dir`, the network built once, decoding and
//! encoding on their own threads so that they overlap the GPU's work. One bad input is
//! reported and skipped; the rest completes.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::mpsc::sync_channel;

use anyhow::{Context, Result, bail};

use pano_gpu::io::naming;

/// Image files a folder contributes.
const IMAGE_KINDS: [&str; 3] = ["png", "jpg", "jpeg"];

/// One input and the files made from it.
pub struct Job {
    pub input: PathBuf,
    pub outputs: Vec<PathBuf>,
    pub preview: Option<PathBuf>,
}

impl Job {
    fn all_outputs(&self) -> Vec<PathBuf> {
        self.outputs.iter().chain(&self.preview).cloned().collect()
    }
}

/// The inputs named by `args`: files as given, the image files of folders (sorted),
/// and glob patterns expanded (sorted). Folders and patterns leave out depth maps
/// (a dataset keeps `NAME_depth.png` beside `NAME.png`), saying how many.
fn expand(args: &[String]) -> Result<Vec<PathBuf>> {
    let mut inputs = Vec::new();
    for arg in args {
        let path = Path::new(arg);
        let mut files: Vec<PathBuf> = if path.is_dir() {
            std::fs::read_dir(path)
                .with_context(|| format!("reading {arg}"))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && IMAGE_KINDS.contains(&extension(p).as_str()))
                .collect()
        } else if arg.contains(['*', '?', '[']) && !path.exists() {
            let files: Vec<PathBuf> = glob::glob(arg)
                .with_context(|| format!("{arg}: not a valid pattern"))?
                .filter_map(|p| p.ok())
                .filter(|p| p.is_file())
                .collect();
            if files.is_empty() {
                bail!("{arg}: no file matches");
            }
            files
        } else {
            inputs.push(path.to_path_buf());
            continue;
        };
        let before = files.len();
        files.retain(|p| !naming::is_depth_map(p));
        if files.len() < before {
            eprintln!(
                "{arg}: left out {} depth maps (EXRs, 16-bit grey PNGs and files named *_depth*)",
                before - files.len()
            );
        }
        if files.is_empty() {
            bail!("{arg}: no panorama, only depth maps");
        }
        files.sort();
        inputs.extend(files);
    }
    if inputs.is_empty() {
        bail!("no input images in {}", args.join(" "));
    }
    Ok(inputs)
}

/// The jobs of a command. Without `out_dir`, one input and the outputs as given. With
/// it, every input, each `-o` (and the preview) read as a suffix of the input's name:
/// `--out-dir out -o .exr -o _cloud.ply` makes `out/NAME.exr` and `out/NAME_cloud.ply`.
///
/// Output kinds are checked for every job; one job's outputs are also checked for
/// existing files now, before any work (see `check_outputs`).
pub fn jobs(
    images: &[String],
    out_dir: Option<&Path>,
    outputs: &[PathBuf],
    preview: Option<&Path>,
    overwrite: bool,
    kinds: &[&str],
) -> Result<Vec<Job>> {
    let inputs = expand(images)?;
    let known = |job: &Job| -> Result<()> {
        for out in job.all_outputs() {
            if !kinds.contains(&extension(&out).as_str()) {
                bail!(
                    "{}: unknown output kind (use .{})",
                    out.display(),
                    kinds.join(", .")
                );
            }
        }
        Ok(())
    };
    let Some(dir) = out_dir else {
        if inputs.len() > 1 {
            bail!(
                "{} inputs: name an output folder with --out-dir (each -o is then a suffix, e.g. -o .exr)",
                inputs.len()
            );
        }
        let job = Job {
            input: inputs[0].clone(),
            outputs: outputs.to_vec(),
            preview: preview.map(Path::to_path_buf),
        };
        known(&job)?;
        check_outputs(&job.input, &job.all_outputs(), overwrite, kinds)?;
        return Ok(vec![job]);
    };
    let named = |input: &Path, suffix: &Path| {
        let stem = input
            .file_stem()
            .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
        dir.join(format!("{stem}{}", suffix.display()))
    };
    let mut seen = std::collections::HashSet::new();
    inputs
        .into_iter()
        .map(|input| {
            let job = Job {
                outputs: outputs.iter().map(|s| named(&input, s)).collect(),
                preview: preview.map(|s| named(&input, s)),
                input,
            };
            known(&job)?;
            // Two inputs of one name (a.png, a.jpg) would write the same files.
            for out in job.all_outputs() {
                if !seen.insert(out.clone()) {
                    bail!(
                        "{} would be written twice (inputs with the same name)",
                        out.display()
                    );
                }
            }
            Ok(job)
        })
        .collect::<Result<Vec<_>>>()
        .and_then(|jobs| {
            if let [job] = jobs.as_slice() {
                check_outputs(&job.input, &job.all_outputs(), overwrite, kinds)?;
            }
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            Ok(jobs)
        })
}

/// The depth map in folder `dir` of `input`'s view, of one of `kinds`: `NAME.exr`,
/// `NAME_depth.png`, `X_depth.exr` for `X_rgb.png` (`pano_gpu::io::naming`), never
/// a panorama of the same name.
fn named_like(dir: &Path, input: &Path, kinds: &[&str]) -> Result<PathBuf> {
    let stem = input.file_stem().unwrap_or_default().to_string_lossy();
    let view = naming::view_of(&stem);
    let mut candidates: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && kinds.contains(&extension(p).as_str()))
        .collect();
    candidates.sort();
    naming::file_of_view(&candidates, &view, "depth", naming::is_depth_map)
        .cloned()
        .with_context(|| {
            format!(
                "no depth map of {view} ({view}.{{{k}}} or {view}_depth.{{{k}}}) in {}",
                dir.display(),
                k = kinds.join(",")
            )
        })
}

/// Checks a further map's argument (`flag`, e.g. `--depth`): a file for one image, or
/// with `--out-dir` a folder of maps named like the images.
pub fn check_map_arg(flag: &str, path: &Path, out_dir: Option<&Path>) -> Result<()> {
    anyhow::ensure!(
        path.is_dir() == out_dir.is_some(),
        "{}: {flag} is a map for one image, or a folder of maps with --out-dir",
        path.display()
    );
    Ok(())
}

/// The further map a job reads beside its image (a depth or sparse map: `what`), given
/// as `path`: that file, or with a folder the one named like the job's input (.exr or
/// .png). Refused where one of the job's outputs would replace it.
pub fn map_for(job: &Job, path: &Path, what: &str) -> Result<PathBuf> {
    let map = if path.is_dir() {
        named_like(path, &job.input, &["exr", "png"])?
    } else {
        path.to_path_buf()
    };
    let canonical = map.canonicalize().ok();
    if let Some(out) = job
        .all_outputs()
        .iter()
        .find(|p| p.canonicalize().ok().is_some_and(|p| Some(p) == canonical))
    {
        bail!("{}: the output would replace the {what}", out.display());
    }
    Ok(map)
}

/// Runs every job (made by [`jobs`], which checked a single job's outputs): `decode`
/// on one thread, `infer` (the GPU) on this one, `encode` on another, two items in
/// flight between them. A single job fails with its error; of several, the failed ones
/// (and those whose outputs exist, without `overwrite`) are reported and skipped, with
/// a progress bar, and an error at the end counts them.
pub fn run<D: Send, R: Send>(
    jobs: &[Job],
    overwrite: bool,
    kinds: &[&str],
    decode: impl Fn(&Job) -> Result<D> + Sync,
    mut infer: impl FnMut(D) -> Result<R>,
    encode: impl Fn(&Job, R) -> Result<Vec<String>> + Sync,
) -> Result<()> {
    if let [job] = jobs {
        let result = infer(decode(job)?)?;
        for line in encode(job, result)? {
            eprintln!("{line}");
        }
        return Ok(());
    }
    let bar = indicatif::ProgressBar::new(jobs.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} {msg} [{elapsed}, {eta} left]",
        )
        .expect("a valid template"),
    );
    let failures = Mutex::new(Vec::new());
    let fail = |i: usize, e: anyhow::Error| {
        // Printed above the bar, and also when stderr is not a terminal (no bar).
        bar.suspend(|| eprintln!("{}: {e:#}; skipped", jobs[i].input.display()));
        failures.lock().expect("not poisoned").push(i);
        bar.inc(1);
    };
    let (decode, encode, fail, bar) = (&decode, &encode, &fail, &bar);
    std::thread::scope(|scope| {
        let (to_gpu, from_decoder) = sync_channel::<(usize, D)>(2);
        let (to_encoder, from_gpu) = sync_channel::<(usize, R)>(2);
        // Each thread owns its sender, so the channel closes when the thread is done.
        scope.spawn(move || {
            for (i, job) in jobs.iter().enumerate() {
                let decoded = check_outputs(&job.input, &job.all_outputs(), overwrite, kinds)
                    .and_then(|()| decode(job));
                match decoded {
                    Ok(d) => {
                        if to_gpu.send((i, d)).is_err() {
                            return;
                        }
                    }
                    Err(e) => fail(i, e),
                }
            }
        });
        scope.spawn(move || {
            for (i, result) in from_gpu {
                match encode(&jobs[i], result) {
                    Ok(_) => {
                        bar.set_message(
                            jobs[i]
                                .input
                                .file_name()
                                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
                        );
                        bar.inc(1);
                    }
                    Err(e) => fail(i, e),
                }
            }
        });
        for (i, d) in from_decoder {
            match infer(d) {
                Ok(r) => {
                    if to_encoder.send((i, r)).is_err() {
                        break;
                    }
                }
                Err(e) => fail(i, e),
            }
        }
        drop(to_encoder);
    });
    bar.finish();
    let failed = failures.into_inner().expect("not poisoned").len();
    if failed > 0 {
        bail!(
            "{failed} of {} inputs failed or were skipped (listed above)",
            jobs.len()
        );
    }
    eprintln!("{} inputs done", jobs.len());
    Ok(())
}

pub fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_lowercase()
}

/// Refuses unknown output kinds, an output that is the input, and existing files
/// unless `overwrite`: nothing a user gave is replaced by accident.
pub fn check_outputs(
    input: &Path,
    outputs: &[PathBuf],
    overwrite: bool,
    kinds: &[&str],
) -> Result<()> {
    for path in outputs {
        if !kinds.contains(&extension(path).as_str()) {
            bail!(
                "{}: unknown output kind (use .{})",
                path.display(),
                kinds.join(", .")
            );
        }
        if path
            .canonicalize()
            .ok()
            .is_some_and(|p| input.canonicalize().ok() == Some(p))
        {
            bail!("{}: the output would replace the input", path.display());
        }
        if path.exists() && !overwrite {
            bail!("{} exists (pass --overwrite to replace it)", path.display());
        }
    }
    Ok(())
}
