<?xml version="1.0" encoding="utf-8"?>
<!-- several_lights.xml with fitted materials replaced by phongval_phong (classic): clay, floor_white, plastic -->
<scene version="3.0.0">
    <path value="../../reference_scenes" />
    <integrator type="direct" />
    <sensor type="perspective">
        <float name="fov" value="40" />
        <transform name="to_world">
            <lookat origin="0, 2.5, 6" target="0, 0.8, 0" up="0, 1, 0" />
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64" />
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160" />
            <integer name="height" value="120" />
            <rfilter type="box" />
        </film>
    </sensor>
    <bsdf type="phongval_phong" id="floor_white">
        <rgb name="k_d" value="0.15915486617568173, 0.15915486594340097, 0.15915486604300716" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90" />
            <scale value="6" />
        </transform>
        <ref id="floor_white" />
    </shape>
    <bsdf type="phongval_phong" id="clay">
        <rgb name="k_d" value="0.2228161599081218, 0.15915439947752202, 0.09549264252947828" />
        <rgb name="k_s" value="0.0, 0.0, 0.0" />
        <float name="n" value="1.0" />
        <string name="variant" value="classic" />
    </bsdf>
    <bsdf type="phongval_phong" id="plastic">
        <rgb name="k_d" value="0.05878274650583868, 0.1473476015732067, 0.08829885507088171" />
        <rgb name="k_s" value="0.34560117093360865, 0.3593622393107159, 0.3502120235016466" />
        <float name="n" value="50.732794442920884" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="left">
        <point name="center" value="-1.2, 1, 0" />
        <float name="radius" value="0.9" />
        <ref id="clay" />
    </shape>
    <shape type="sphere" id="right">
        <point name="center" value="1.2, 1, 0" />
        <float name="radius" value="0.9" />
        <ref id="plastic" />
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="-2, 5, 3" />
        <rgb name="intensity" value="30, 30, 30" />
    </emitter>
    <emitter type="spot" id="spot">
        <transform name="to_world">
            <lookat origin="1, 6, 3" target="0, 0.5, 0" />
        </transform>
        <rgb name="intensity" value="120, 120, 120" />
        <float name="cutoff_angle" value="30" />
        <float name="beam_width" value="20" />
    </emitter>
    <emitter type="directional" id="sun">
        <vector name="direction" value="0.5, -1, -0.4" />
        <rgb name="irradiance" value="0.8, 0.8, 0.8" />
    </emitter>
</scene>
