# odoless in CI: an example for GitHub Actions (README, "In CI"). It builds once, runs the
# scenario suite with its JUnit report as an artifact, and runs a parameter sweep as a matrix
# of shards whose runs a last job merges and ranks. tests/ci_recipe.rs runs the sweep's steps
# below locally and checks that the merged ranking is the unsharded sweep's.
name: odoless

on:
  push:
  pull_request:
  workflow_dispatch:

env:
  CARGO_TERM_COLOR: never
  # The sweep: scenario files or folders, then its grid (`odoless sweep --help`). Each shard
  # runs every N-th run of the grid (`--shard K/N`, N = the matrix's size below).
  SWEEP_SCENARIOS: scenarios/
  SWEEP_GRID: --param slam.window_linear_m=0.03,0.05 --seeds 3

jobs:
  build:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
        with:
          components: rustfmt, clippy
      - uses: Swatinem/rust-cache@v2
      # Cheap checks first. The tests read real logs from ../shared/ beside the project
      # (README); put them there before this step in a repository that has them.
      - run: cargo fmt --all --check
      - run: cargo clippy --workspace --all-targets -- -D warnings
      - run: cargo build --release
      - uses: actions/upload-artifact@v4
        with:
          name: odoless
          path: target/release/odoless
          retention-days: 3

  suite:
    needs: build
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/download-artifact@v4
        with:
          name: odoless
          path: bin
      - run: chmod +x bin/odoless && echo "$PWD/bin" >> "$GITHUB_PATH"
      # Exit code 1 when a scenario misses its expectation, 2 for a scenario that cannot run:
      # the job fails, and the reports (JUnit, and report.html for people) are uploaded all the
      # same.
      - run: odoless run scenarios/ --out out/suite --junit out/suite/junit.xml --html out/suite/report.html
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: suite-report
          path: out/suite

  sweep:
    needs: build
    runs-on: ubuntu-latest
    strategy:
      fail-fast: false
      matrix:
        shard: [1, 2, 3]
    steps:
      - uses: actions/checkout@v4
      - uses: actions/download-artifact@v4
        with:
          name: odoless
          path: bin
      - run: chmod +x bin/odoless && echo "$PWD/bin" >> "$GITHUB_PATH"
      - run: odoless sweep $SWEEP_SCENARIOS $SWEEP_GRID --jobs 2 --shard ${{ matrix.shard }}/${{ strategy.job-total }} --out out/shard-${{ matrix.shard }}
      - uses: actions/upload-artifact@v4
        with:
          name: sweep-shard-${{ matrix.shard }}
          path: out/shard-${{ matrix.shard }}

  rank:
    needs: sweep
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/download-artifact@v4
        with:
          name: odoless
          path: bin
      - run: chmod +x bin/odoless && echo "$PWD/bin" >> "$GITHUB_PATH"
      - uses: actions/download-artifact@v4
        with:
          pattern: sweep-shard-*
          path: shards
      - run: |
          odoless sweep merge shards/* --out out/sweep > ranking.txt
          cat ranking.txt
          { echo '```'; cat ranking.txt; echo '```'; } >> "$GITHUB_STEP_SUMMARY"
      - uses: actions/upload-artifact@v4
        with:
          name: sweep
          path: |
            out/sweep
            ranking.txt
