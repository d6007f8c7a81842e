<?xml version="1.0" encoding="utf-8"?>
<!-- roughconductor_directional.xml with fitted materials replaced by phongval_phong (classic): floor_white, gold -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="2" />
    </integrator>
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
        <rgb name="k_d" value="0.17356703037240348, 0.1735669632976066, 0.17356677685791197" />
        <rgb name="k_s" value="1.522038453701976, 1.522145895293569, 1.5224541350457657" />
        <float name="n" value="3.442225864486542" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <rotate x="1" angle="-90" />
            <scale value="6" />
        </transform>
        <ref id="floor_white" />
    </shape>
    <bsdf type="phongval_phong" id="gold">
        <rgb name="k_d" value="0.12946558883410464, 0.1077425667976089, 0.04469742400323211" />
        <rgb name="k_s" value="1.517547670516871, 1.2616636369268872, 0.5288162015679734" />
        <float name="n" value="13.073659739532953" />
        <string name="variant" value="classic" />
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 1, 0" />
        <float name="radius" value="1" />
        <ref id="gold" />
    </shape>
    <emitter type="directional" id="sun">
        <vector name="direction" value="-0.4, -1, -0.5" />
        <rgb name="irradiance" value="3, 3, 3" />
    </emitter>
    <emitter type="constant" id="sky">
        <rgb name="radiance" value="0.2, 0.2, 0.2" />
    </emitter>
</scene>
