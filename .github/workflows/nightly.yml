# Nightly verification (example). Runs the nightly suite every night, keeps the
# metric history and the accepted baseline between nights in the Actions cache, and
# publishes the report as an artifact. Accept a night as the new baseline by running
# the workflow by hand with "accept" ticked (Actions > nightly > Run workflow).
#
# Cost: reports/suites/nightly.toml is about 16 core-hours (see its header); a
# GitHub-hosted job stops after 6 hours, so give it at least 4 cores (the standard
# runner of a public repository, or a larger runner) or a self-hosted machine, and
# set --jobs to its core count. Throughput is gated only against a baseline from the
# same host (throughput_same_host_only), as hosted runners differ from night to night.
name: nightly

on:
  schedule:
    - cron: "17 2 * * *"        # 02:17 UTC every night
  workflow_dispatch:
    inputs:
      accept:
        description: "make this night the new baseline"
        type: boolean
        default: false
      suite:
        description: "suite file"
        default: "reports/suites/nightly.toml"

concurrency:
  group: nightly
  cancel-in-progress: false

jobs:
  nightly:
    runs-on: ubuntu-latest
    timeout-minutes: 360
    env:
      OUT: reports/nightly
      SUITE: ${{ inputs.suite || 'reports/suites/nightly.toml' }}
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip

      # as README.md says ("Install and run"), plus the Dask extra
      - name: Install
        run: python3 -m pip install -e '.[test,dask]'

      # history and baseline of the previous nights (the newest cache whose key
      # starts with the prefix); runs are not cached: every night reruns them
      - name: Restore history and baseline
        uses: actions/cache/restore@v4
        with:
          path: |
            ${{ env.OUT }}/history
            ${{ env.OUT }}/baseline
          key: nightly-history-${{ runner.os }}-${{ github.run_id }}
          restore-keys: |
            nightly-history-${{ runner.os }}-

      - name: Run the nightly suite
        id: night
        run: |
          set +e
          sph-harness nightly --suite "$SUITE" --out "$OUT" --jobs "$(nproc)" \
            ${{ inputs.accept && '--accept' || '' }}
          echo "status=$?" >> "$GITHUB_OUTPUT"

      # saved even when the night failed: a regression belongs in the history too
      - name: Save history and baseline
        if: always()
        uses: actions/cache/save@v4
        with:
          path: |
            ${{ env.OUT }}/history
            ${{ env.OUT }}/baseline
          key: nightly-history-${{ runner.os }}-${{ github.run_id }}

      - name: Upload the report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: nightly-report-${{ github.run_number }}
          path: |
            ${{ env.OUT }}/report
            ${{ env.OUT }}/nightly.json
            ${{ env.OUT }}/runs/*.md
            ${{ env.OUT }}/runs/*.csv
            ${{ env.OUT }}/runs/*.png
          retention-days: 30

      - name: Verdict
        run: |
          status='${{ steps.night.outputs.status }}'
          if [ "$status" != "0" ]; then
            echo "::error::nightly verification failed (exit $status); see the report artifact"
            exit 1
          fi
