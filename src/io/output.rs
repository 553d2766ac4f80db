//! A run folder that appears only when complete.
//!
//! Work is written into a hidden staging folder beside the destination and renamed onto it at
//! the end (a rename within one file system is atomic). If anything fails, or the value is
//! dropped without [`StagedDir::commit`], the staging folder is removed and the destination is
//! untouched: a failed run never leaves a half-written folder, and never destroys an old one.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("{}: already exists (pass --overwrite to replace it once the new run succeeds)", path.display())]
    Exists { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// A staging folder for `dest`.
#[derive(Debug)]
pub struct StagedDir {
    dest: PathBuf,
    staging: Option<tempfile::TempDir>,
    overwrite: bool,
}

impl StagedDir {
    /// Starts a run folder. Fails at once if `dest` exists and `overwrite` is false.
    pub fn create(dest: &Path, overwrite: bool) -> Result<Self, OutputError> {
        if dest.exists() && !overwrite {
            return Err(OutputError::Exists {
                path: dest.to_path_buf(),
            });
        }
        let parent = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(io_err(&parent))?;
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let staging = tempfile::Builder::new()
            .prefix(&format!(".{name}.partial-"))
            .tempdir_in(&parent)
            .map_err(io_err(&parent))?;
        Ok(Self {
            dest: dest.to_path_buf(),
            staging: Some(staging),
            overwrite,
        })
    }

    /// Where to write files now.
    pub fn path(&self) -> &Path {
        self.staging
            .as_ref()
            .expect("staging folder lives until commit")
            .path()
    }

    /// A file inside the staging folder.
    pub fn join(&self, name: &str) -> PathBuf {
        self.path().join(name)
    }

    /// Moves the finished folder onto its destination (replacing an old one only now, when
    /// `overwrite` was given) and returns the destination.
    pub fn commit(mut self) -> Result<PathBuf, OutputError> {
        let staging = self.staging.take().expect("commit runs once").keep();
        if self.dest.exists() && self.overwrite {
            let old = self.dest.with_file_name(format!(
                ".{}.old-{}",
                self.dest
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                std::process::id()
            ));
            std::fs::rename(&self.dest, &old).map_err(io_err(&self.dest))?;
            if let Err(source) = std::fs::rename(&staging, &self.dest) {
                let _ = std::fs::rename(&old, &self.dest);
                let _ = std::fs::remove_dir_all(&staging);
                return Err(OutputError::Io {
                    path: self.dest.clone(),
                    source,
                });
            }
            std::fs::remove_dir_all(&old).map_err(io_err(&old))?;
        } else {
            std::fs::rename(&staging, &self.dest).map_err(|source| {
                let _ = std::fs::remove_dir_all(&staging);
                OutputError::Io {
                    path: self.dest.clone(),
                    source,
                }
            })?;
        }
        Ok(self.dest.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dropped_staging_leaves_nothing_and_commit_replaces_only_on_request() {
        let root = tempfile::tempdir().unwrap();
        let dest = root.path().join("run");
        {
            let staged = StagedDir::create(&dest, false).unwrap();
            std::fs::write(staged.join("a.txt"), "x").unwrap();
        }
        assert!(!dest.exists());
        assert_eq!(
            std::fs::read_dir(root.path()).unwrap().count(),
            0,
            "staging folder removed"
        );

        let staged = StagedDir::create(&dest, false).unwrap();
        std::fs::write(staged.join("a.txt"), "first").unwrap();
        staged.commit().unwrap();
        assert!(matches!(
            StagedDir::create(&dest, false),
            Err(OutputError::Exists { .. })
        ));

        let staged = StagedDir::create(&dest, true).unwrap();
        assert_eq!(
            std::fs::read_to_string(dest.join("a.txt")).unwrap(),
            "first",
            "old kept until commit"
        );
        std::fs::write(staged.join("a.txt"), "second").unwrap();
        staged.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(dest.join("a.txt")).unwrap(),
            "second"
        );
        assert_eq!(std::fs::read_dir(root.path()).unwrap().count(), 1);
    }
}
