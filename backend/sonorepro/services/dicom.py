"""Export a scan's ultrasound frames as one DICOM file: US Multi-frame Image Storage, pseudonym only.

A hospital PACS takes this: 8-bit MONOCHROME2 frames, their timing (Frame Time Vector, ms between frames) and
pixel spacing (the ultrasound region's physical deltas in cm, and Pixel Spacing in mm). Patient Name and ID carry
the pseudonymous code; Patient Identity Removed is YES.
"""

from __future__ import annotations

import io
import tempfile
import uuid
from datetime import datetime
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from sqlalchemy.orm import Session

from sonorepro.services.errors import ConflictError
from sonorepro.services.scans import get_scan
from sonorepro.store.blobs import BlobStore

US_MULTIFRAME_STORAGE = "1.2.840.10008.5.1.4.1.1.3.1"
_UID_ROOT = "1.2.826.0.1.3680043.8.498."  # pydicom's root, with entropy from the scan id: re-exports are identical


def frames_to_dicom(
    frames: NDArray[np.uint8],
    t_ns: NDArray[np.int64],
    mm_per_pixel: tuple[float, float],
    *,
    patient_code: str,
    scan_id: uuid.UUID,
    acquired_at: datetime,
) -> bytes:
    """A DICOM file of ``frames`` (f, rows, cols) uint8 taken at ``t_ns`` (f,) ns, spacing (row, col) mm."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import UID, ExplicitVRLittleEndian, generate_uid

    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    if frames.ndim != 3 or frames.shape[0] == 0:
        raise ValueError(f"expected frames of shape (f>=1, rows, cols), got {frames.shape}")
    if np.shape(t_ns) != (frames.shape[0],):
        raise ValueError(f"expected {frames.shape[0]} frame times, got shape {np.shape(t_ns)}")
    study_uid = generate_uid(_UID_ROOT, entropy_srcs=[str(scan_id), "study"])
    series_uid = generate_uid(_UID_ROOT, entropy_srcs=[str(scan_id), "series"])
    instance_uid = generate_uid(_UID_ROOT, entropy_srcs=[str(scan_id), "instance"])

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = UID(US_MULTIFRAME_STORAGE)
    meta.MediaStorageSOPInstanceUID = instance_uid
    meta.TransferSyntaxUID = ExplicitVRLittleEndian

    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = UID(US_MULTIFRAME_STORAGE)
    ds.SOPInstanceUID = instance_uid
    ds.StudyInstanceUID = study_uid
    ds.SeriesInstanceUID = series_uid
    ds.Modality = "US"
    ds.PatientName = patient_code
    ds.PatientID = patient_code
    ds.PatientIdentityRemoved = "YES"
    ds.DeidentificationMethod = "sonorepro: pseudonymous code only"
    ds.StudyDate = ds.SeriesDate = ds.ContentDate = acquired_at.strftime("%Y%m%d")
    ds.StudyTime = ds.SeriesTime = ds.ContentTime = acquired_at.strftime("%H%M%S")
    ds.StudyID = str(scan_id)[:16]
    ds.SeriesNumber = 1
    ds.InstanceNumber = 1
    ds.Manufacturer = "sonorepro"
    ds.SeriesDescription = "robotic follow-up scan"
    ds.ImageType = ["ORIGINAL", "PRIMARY"]

    count, rows, cols = frames.shape
    ds.NumberOfFrames = count
    ds.Rows, ds.Columns = rows, cols
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = ds.BitsStored = 8
    ds.HighBit = 7
    ds.PixelRepresentation = 0
    ds.PixelData = frames.tobytes()

    times_ms = (np.asarray(t_ns, dtype=np.int64) - int(t_ns[0])) / 1e6
    intervals = np.concatenate([[0.0], np.diff(times_ms)])
    ds.FrameTimeVector = [f"{v:.3f}" for v in intervals]
    ds.FrameTime = f"{float(np.mean(intervals[1:])) if count > 1 else 0.0:.3f}"
    ds.FrameIncrementPointer = (0x0018, 0x1065)  # frames advance by the Frame Time Vector
    ds.PixelSpacing = [f"{mm_per_pixel[0]:.6g}", f"{mm_per_pixel[1]:.6g}"]

    region = Dataset()
    region.RegionSpatialFormat = 1  # 2D
    region.RegionDataType = 1  # tissue
    region.RegionFlags = 0
    region.RegionLocationMinX0, region.RegionLocationMinY0 = 0, 0
    region.RegionLocationMaxX1, region.RegionLocationMaxY1 = cols - 1, rows - 1
    region.PhysicalUnitsXDirection = region.PhysicalUnitsYDirection = 3  # cm
    region.PhysicalDeltaX = float(mm_per_pixel[1]) / 10.0
    region.PhysicalDeltaY = float(mm_per_pixel[0]) / 10.0
    ds.SequenceOfUltrasoundRegions = [region]

    buffer = io.BytesIO()
    ds.save_as(buffer, enforce_file_format=True)
    return buffer.getvalue()


def scan_dicom(db: Session, blobs: BlobStore, scan_id: uuid.UUID, *, scratch_dir: Path) -> bytes:
    """The DICOM export of a finished scan's recording; 409 while there is no recording or no image in it."""
    from sonorepro.recording import read_recording

    scan = get_scan(db, scan_id)
    if scan.recording_sha256 is None:
        raise ConflictError(f"scan {scan_id} has no recording yet (it is {scan.status})")
    scratch_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=scratch_dir) as tmp:
        recording = read_recording(blobs.copy_to(scan.recording_sha256, Path(tmp) / "scan.mcap"))
    images = recording.images
    if len(images.t_ns) == 0:
        raise ConflictError(f"scan {scan_id} recorded no ultrasound frames")
    mm = (float(images.mm_per_pixel[0]), float(images.mm_per_pixel[1]))
    return frames_to_dicom(
        images.frames,
        images.t_ns,
        mm,
        patient_code=scan.patient.code,
        scan_id=scan.id,
        acquired_at=scan.started_at or scan.created_at,
    )
