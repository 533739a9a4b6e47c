"""The service's settings: one `Settings`, read from `RIVETPLAN_*` environment variables.

Every setting has a default that serves one cell on one machine (API.md, "Settings"):

| variable | default | meaning |
|---|---|---|
| RIVETPLAN_DATABASE_URL | sqlite in the data dir | SQLAlchemy URL of the plan store |
| RIVETPLAN_DATA_DIR | ~/.local/share/rivetplan | where the SQLite file lives |
| RIVETPLAN_MAP_FILE | the shipped map | a vibration-map file to use instead |
| RIVETPLAN_ROBOT_FILE | paper robot | robot file (`rivetplan identify`); the map must match |
| RIVETPLAN_MAX_RECORDS | 64 | POST /v1/robot/identify with more records gets 413 too_large |
| RIVETPLAN_MAX_RECORD_SAMPLES | 200000 | records with more samples get 413 too_large |
| RIVETPLAN_API_KEY | unset (no auth) | set: POSTs need `Authorization: Bearer <key>` |
| RIVETPLAN_MAX_BODY_BYTES | 5000000 | larger request bodies get 413 too_large |
| RIVETPLAN_MAX_HOLES | 5000 | patterns with more holes get 413 too_large |
| RIVETPLAN_TIME_LIMIT_S | 60 | the most a plan may run; a request's own limit is capped to it |
| RIVETPLAN_LOG_LEVEL | info | logging level |
| RIVETPLAN_BACKGROUND_ABOVE_HOLES | 200 | larger plans answer 202 and run in the background |
| RIVETPLAN_GZIP_MIN_BYTES | 1000 | responses at least this large are gzipped when accepted |
| RIVETPLAN_WARM_POOL | true | start the workers of large plans (and their solvers) at start-up |
| RIVETPLAN_MAX_BLOW_SAMPLES | 200000000 | holes x 4 branches x blows x samples per blow (413) |
| RIVETPLAN_MAX_SAMPLES_PER_RIVET | 1000000 | blows x samples per blow of one pose (413 above) |
| RIVETPLAN_MAX_PLAN_DURATION_S | 14400 | a plan's estimated duration, moves and dwells [s] (413) |
| RIVETPLAN_MAX_MOVE_SAMPLES | 60000 | one move's validation samples at 1 ms: a 60 s move (413) |
| RIVETPLAN_MAX_DOWNLOAD_SAMPLES | 10000000 | rows of one download, duration x rate_hz (413) |
| RIVETPLAN_MAX_DOWNLOADS | 2 | trajectory downloads streaming at once; more get 429 busy |
| RIVETPLAN_DOWNLOAD_SPOOL_SAMPLES | 500000 | rows up to which a download is sampled once |
| RIVETPLAN_MIN_FREE_BYTES | 50000000 | less free space: /readyz 503 store_unavailable |
| RIVETPLAN_JOINT_NAMES | the robot model's (j1,j2,j3) | joint names of the downloads, `a,b,c` |
| RIVETPLAN_BASE_FRAME | base_link | frame_id of the joint_trajectory download's header |
| RIVETPLAN_MAX_CANDIDATES | 5000 | placement advice over more candidate frames gets 413 too_large |
| RIVETPLAN_SOLVER_DIR | ~/.cache/rivetplan/solvers | compiled OCP NLPs (`rivetplan solvers`) |
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from planner.budget import Budget
from planner.errors import InvalidParameterError
from planner.export import DEFAULT_FRAME_ID, check_joint_names

_BUDGET = Budget()


def _default_data_dir() -> Path:
    return Path.home() / ".local" / "share" / "rivetplan"


class Settings(BaseSettings):
    """The service's configuration (environment variables `RIVETPLAN_<NAME>`)."""

    model_config = SettingsConfigDict(env_prefix="RIVETPLAN_", extra="ignore", frozen=True)

    database_url: str | None = Field(
        default=None, description="SQLAlchemy URL of the plan store; default SQLite in data_dir"
    )
    data_dir: Path = Field(default_factory=_default_data_dir,
                           description="directory of the default SQLite store")
    map_file: Path | None = Field(default=None,
                                  description="vibration-map file; default the shipped map")
    robot_file: Path | None = Field(default=None,
                                    description="robot file (rivetplan identify); default the "
                                                "paper's robot with zeta 0.02")
    max_records: int = Field(default=64, ge=1, description="records in one identification")
    max_record_samples: int = Field(default=200_000, ge=1,
                                    description="samples (rows) in one ring-down record")
    api_key: str | None = Field(default=None,
                                description="when set, POST endpoints need this Bearer key")
    max_body_bytes: int = Field(default=5_000_000, ge=1, description="request body limit [B]")
    max_holes: int = Field(default=5000, ge=1, description="holes allowed in one pattern")
    time_limit_s: float = Field(default=60.0, gt=0, description="longest a plan may run [s]")
    log_level: str = Field(default="info", description="logging level")
    background_above_holes: int = Field(
        default=200, ge=0, description="plans with more holes run in the background (202)"
    )
    gzip_min_bytes: int = Field(default=1000, ge=0, description="smallest gzipped response [B]")
    warm_pool: bool = Field(
        default=True, description="start the planner's worker processes and build their "
        "solvers at start-up, so that the first large plan does not wait for them")

    max_blow_samples: int = Field(default=_BUDGET.max_blow_samples, ge=1,
                                  description="holes x branches x blows x samples per blow")
    max_samples_per_rivet: int = Field(default=_BUDGET.max_samples_per_rivet, ge=1,
                                       description="blows x samples per blow, one pose")
    max_plan_duration_s: float = Field(default=_BUDGET.max_plan_duration_s, gt=0,
                                       description="a plan's estimated duration [s]")
    max_move_samples: int = Field(default=_BUDGET.max_move_samples, ge=1,
                                  description="one move's validation samples (1 ms step)")
    max_download_samples: int = Field(default=_BUDGET.max_download_samples, ge=1,
                                      description="rows of one download (duration x rate)")
    max_downloads: int = Field(default=2, ge=1, description="downloads streaming at once")
    download_spool_samples: int = Field(
        default=500_000, ge=0, description="rows up to which a json or joint_trajectory "
        "download keeps its later columns in temporary files (one sampling pass) instead of "
        "sampling the plan again per column")
    min_free_bytes: int = Field(default=50_000_000, ge=0,
                                description="free space the store needs to be ready [B]")

    def budget(self) -> Budget:
        """The planner's work limits from these settings."""
        return Budget(max_blow_samples=self.max_blow_samples,
                      max_samples_per_rivet=self.max_samples_per_rivet,
                      max_plan_duration_s=self.max_plan_duration_s,
                      max_move_samples=self.max_move_samples,
                      max_download_samples=self.max_download_samples)

    joint_names: Annotated[tuple[str, ...] | None, NoDecode] = Field(
        default=None, description="the downloads' joint names, j1..j3 in order (comma-"
        "separated in the environment); default the robot model's")
    base_frame: str = Field(default=DEFAULT_FRAME_ID, min_length=1,
                            description="frame_id of the joint_trajectory download's header")

    @field_validator("joint_names", mode="before")
    @classmethod
    def _split_names(cls, value):
        if isinstance(value, str):
            value = [] if value.strip() == "" else [n.strip() for n in value.split(",")]
        if value is None or len(value) == 0:
            return None
        try:
            return check_joint_names(value)
        except InvalidParameterError as exc:
            raise ValueError(exc.message) from None
    max_candidates: int = Field(
        default=5000, ge=1, description="candidate frames allowed in one placement advice")

    @field_validator("database_url", "map_file", "robot_file", "api_key", mode="before")
    @classmethod
    def _empty_is_unset(cls, value):
        return None if isinstance(value, str) and value.strip() == "" else value

    def resolved_database_url(self) -> str:
        """The store's URL: the configured one, else a SQLite file in `data_dir`."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'rivetplan.sqlite3').resolve()}"
