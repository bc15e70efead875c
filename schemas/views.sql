-- The growbw catalog: one view per table, over every registered run's Parquet files.
-- `growbw` fills in {files} (the list of globs of a table under every registered run)
-- and creates the views whose tables exist; re-running it picks up new kinds of table.
-- Files of one table from many runs are read as one, columns matched by name.
-- view: runs
CREATE OR REPLACE VIEW runs AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: corridors
CREATE OR REPLACE VIEW corridors AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: corridor_lengths
CREATE OR REPLACE VIEW corridor_lengths AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: sensor_model
CREATE OR REPLACE VIEW sensor_model AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: actuator_model
CREATE OR REPLACE VIEW actuator_model AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: rounds
CREATE OR REPLACE VIEW rounds AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: usage
CREATE OR REPLACE VIEW usage AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: metrics
CREATE OR REPLACE VIEW metrics AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: posteriors
CREATE OR REPLACE VIEW posteriors AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: reports
CREATE OR REPLACE VIEW reports AS SELECT DISTINCT * FROM read_parquet({files}, union_by_name = true);
-- view: logs
CREATE OR REPLACE VIEW logs AS SELECT DISTINCT * FROM read_parquet({files}, union_by_name = true);
-- view: localization
CREATE OR REPLACE VIEW localization AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: robot_sensor_model
CREATE OR REPLACE VIEW robot_sensor_model AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: robot_actuator_model
CREATE OR REPLACE VIEW robot_actuator_model AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: fleet_health
CREATE OR REPLACE VIEW fleet_health AS SELECT * FROM read_parquet({files}, union_by_name = true);
-- view: map_issues
CREATE OR REPLACE VIEW map_issues AS SELECT * FROM read_parquet({files}, union_by_name = true);
