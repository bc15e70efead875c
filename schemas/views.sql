-- The growbw catalog: one view per table, over every registered run's Parquet files.
--
-- `growbw` fills in the placeholders each time it registers a run: {files} is the list of
-- the table's files below every registered directory (hidden entries and temporaries left
-- out), {stamps} the stamp file (`run_id`) of every directory holding run tables, {columns}
-- the table's columns (schemas/NAME.arrow.json) and {empty} a typed empty row set of them,
-- so that every view has its columns even when no file of it is left.
--
-- Keys (CONTRACT section 6): a file of a run table is read only from a complete run (its
-- directory's stamp names the run_id its rows carry), and each run_id from one directory,
-- so run_id is a key of `runs`, (run_id, corridor) of `corridors`, (run_id, log_id, step)
-- of `posteriors`, and a join on run_id never multiplies rows. A file or directory removed
-- since registration reads as empty (allow_empty): it drops out and no query fails.

-- view: growbw_complete_runs
-- One row per run_id: the directory that holds it complete. The same run learned into two
-- directories: the one whose stamp was written last wins (then the greater path).
CREATE OR REPLACE VIEW growbw_complete_runs AS
SELECT run_id, run_dir FROM (
    SELECT trim(content, chr(10) || chr(13) || ' ') AS run_id,
           parse_dirpath(filename) AS run_dir,
           row_number() OVER (
               PARTITION BY trim(content, chr(10) || chr(13) || ' ')
               ORDER BY last_modified DESC, filename DESC) AS newest
    FROM read_text({stamps})
) WHERE newest = 1;

-- template: run
-- runs corridors corridor_lengths sensor_model actuator_model rounds usage metrics posteriors
-- map_issues robot_sensor_model robot_actuator_model fleet_health
CREATE OR REPLACE VIEW "{name}" AS
SELECT {columns}
FROM (SELECT * FROM read_parquet({files}, union_by_name = true, filename = true, allow_empty = true)
      UNION ALL BY NAME {empty}) t
JOIN growbw_complete_runs r ON parse_dirpath(t.filename) = r.run_dir AND t.run_id = r.run_id;

-- template: shared
-- reports logs
-- (the logs a run was learned from: the same log under two runs is one row)
CREATE OR REPLACE VIEW "{name}" AS
SELECT DISTINCT {columns}
FROM (SELECT * FROM read_parquet({files}, union_by_name = true, filename = true, allow_empty = true)
      UNION ALL BY NAME {empty}) t;

-- template: plain
-- localization
CREATE OR REPLACE VIEW "{name}" AS
SELECT {columns}
FROM (SELECT * FROM read_parquet({files}, union_by_name = true, filename = true, allow_empty = true)
      UNION ALL BY NAME {empty}) t;
