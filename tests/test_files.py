"""Whole-file writes (``pbrl_gym._files``) through the wrappers' ``save``."""

from __future__ import annotations

import os

import gymnasium as gym
import torch

from pbrl_gym import PreferenceEnv


def test_a_saved_file_reaches_the_disk_before_it_replaces_the_old_one(tmp_path, monkeypatch):
    events = []
    fsync, replace = os.fsync, os.replace

    def logged_fsync(fd):
        events.append(("fsync", os.fstat(fd).st_ino))
        fsync(fd)

    def logged_replace(src, dst):
        events.append(("replace", os.stat(src).st_ino))
        replace(src, dst)

    monkeypatch.setattr(os, "fsync", logged_fsync)
    monkeypatch.setattr(os, "replace", logged_replace)
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, seed=0)
    path = tmp_path / "prefs.pt"
    path.write_bytes(b"the previous checkpoint")
    env.save(path)
    monkeypatch.undo()
    written, folder = os.stat(path).st_ino, os.stat(tmp_path).st_ino
    # the new file's data is flushed, then it replaces the old one, then the rename is flushed
    assert events == [("fsync", written), ("replace", written), ("fsync", folder)]
    assert torch.load(path, weights_only=False)["segment_length"] == 5
    assert not os.path.exists(f"{path}.tmp")


def test_a_file_system_that_cannot_sync_a_folder_still_saves(tmp_path, monkeypatch):
    import stat

    fsync = os.fsync

    def no_folder_sync(fd):  # as some network and FUSE mounts answer
        if stat.S_ISDIR(os.fstat(fd).st_mode):
            raise OSError(22, "Invalid argument")
        fsync(fd)

    monkeypatch.setattr(os, "fsync", no_folder_sync)
    env = PreferenceEnv(gym.make("Pendulum-v1"), segment_length=5, seed=0)
    env.save(tmp_path / "prefs.pt")
    assert torch.load(tmp_path / "prefs.pt", weights_only=False)["segment_length"] == 5
