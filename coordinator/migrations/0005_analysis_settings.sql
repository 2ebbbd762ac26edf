-- Analysis settings (issue 14): a point's modes, estimator and fit window
-- (JSON of sweep::AnalysisSettings). NULL for points stored before: they
-- were analysed with the x mode, the fitted C(0) and the 0.8:0.2 window.
ALTER TABLE points ADD COLUMN analysis_settings TEXT;
