# sportcap process: the default pipeline, every setting at its default. A pipeline config holds
# only the keys it changes, under the sections venue, ingest, detector, tracker, pose, outputs and
# analytics (configs/pipeline/fit.yaml is one); `sportcap config show default` prints every key
# with its value, and the settings dataclasses document each one (sportcap/pipeline.py:
# PipelineConfig and its sections; sportcap.detect.DetectorConfig; sportcap.track.TrackerConfig;
# sportcap.sparkle.fit.FitConfig). Unknown keys and wrong types are errors naming file and key.
{}
